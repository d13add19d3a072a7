"""Vessel data for the MMG model: a frozen dataclass loaded from a TOML vessel file.

A vessel file is a TOML document with one table per part of the model. Every value is an
inline table ``key = { value = ..., source = "..." }`` so that each number carries where it
came from. Angles in the file are in degrees (unit in the key name); the ``Vessel`` holds SI
(rad, rad/s). See docs/ship-model.md for the meaning of each coefficient.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

__all__ = [
    "ASTERN_KT_RATIO_DEFAULT",
    "VESSEL_DIR",
    "Vessel",
    "VesselFileError",
    "list_vessels",
    "load_vessel",
    "vessel_to_document",
]

VESSEL_DIR = Path(__file__).with_name("vessels")

_DEG = math.pi / 180.0

ASTERN_KT_RATIO_DEFAULT = 0.6
"""K_T,astern(0) / K_T(0) when a vessel file gives no ``kt_astern_k0``.

Astern bollard thrust of a fixed-pitch propeller is commonly put at 0.6-0.7 of the ahead
bollard thrust at the same |n|; 0.6 is the low (conservative for stopping) end. The one
measured pair found in the stored sources, Fossen's Otter USV thrusters (Fossen 2021,
Handbook of Marine Craft Hydrodynamics and Motion Control, 2nd ed.; MSS ``otter.m``:
k_neg/k_pos = 0.01289/0.02216), gives 0.58. See docs/ship-model.md, "Astern".
"""


_T = TypeVar("_T")


class VesselFileError(ValueError):
    """A vessel file that cannot be used; the message is one line naming file, key and rule."""


@dataclass(frozen=True)
class Vessel:
    """Every MMG coefficient, particular, wind area and actuator limit of one vessel (SI)."""

    name: str
    # --- particulars ---
    lpp_m: float
    beam_m: float
    draft_m: float
    displacement_m3: float
    x_g_m: float  # centre of gravity ahead of midship (MMG origin), m
    cb: float
    rho_kg_m3: float
    kzz_over_lpp: float  # yaw radius of gyration / L_pp (I_zG = m (kzz L)^2)
    # --- added masses (non-dimensional, Yasukawa 2015 Eq. 5) ---
    mx_nd: float
    my_nd: float
    jz_nd: float
    # --- hull (non-dimensional, Yasukawa 2015 Eq. 8) ---
    r0_nd: float
    xvv_nd: float
    xvr_nd: float
    xrr_nd: float
    xvvvv_nd: float
    yv_nd: float
    yr_nd: float
    yvvv_nd: float
    yvvr_nd: float
    yvrr_nd: float
    yrrr_nd: float
    nv_nd: float
    nr_nd: float
    nvvv_nd: float
    nvvr_nd: float
    nvrr_nd: float
    nrrr_nd: float
    # --- propeller (Yasukawa 2015 Eq. 10-15); n_propellers equal propellers on one shaft line ---
    n_propellers: int
    prop_diameter_m: float
    kt_k0: float
    kt_k1: float
    kt_k2: float
    t_p: float
    w_p0: float
    x_p_nd: float
    # --- rudder (Yasukawa 2015 Eq. 17-26); n_rudders equal rudders, each behind a propeller ---
    n_rudders: int
    rudder_area_m2: float  # movable area of ONE rudder
    rudder_span_m: float
    t_r: float
    a_h: float
    x_h_nd: float
    x_r_nd: float
    f_alpha: float
    epsilon: float
    kappa: float
    l_r_nd: float
    gamma_r_minus: float  # flow-straightening coefficient for beta_R < 0
    gamma_r_plus: float  # flow-straightening coefficient for beta_R > 0
    # --- wind (Isherwood 1972 regression inputs) ---
    rho_air_kg_m3: float
    wind_loa_m: float
    wind_area_frontal_m2: float
    wind_area_lateral_m2: float
    wind_area_superstructure_m2: float
    wind_perimeter_m: float  # S: perimeter of the lateral projection, waterline and masts excluded
    wind_centroid_from_bow_m: float  # C: centroid of the lateral projection, from the bow
    wind_mast_groups: int  # M: distinct groups of masts in the lateral projection
    # --- actuators ---
    rudder_max_rad: float
    rudder_rate_max_rad_s: float
    n_min_rps: float
    n_max_rps: float
    n_rate_max_rps_s: float
    prop_time_constant_s: float
    service_speed_mps: float
    # --- optional ---
    kq_k0: float | None = None
    kq_k1: float | None = None
    kq_k2: float | None = None
    kt_astern_k0: float | None = None  # K_T,astern(0): astern bollard K_T (n < 0, u = 0)
    reverse_allowed: bool = False
    description: str = ""
    sources: dict[str, str] = field(default_factory=dict, compare=False, hash=False, repr=False)

    # ----------------------------------------------------------------------------------------
    @cached_property
    def mass_kg(self) -> float:
        """Displacement mass m = ρ∇."""
        return self.rho_kg_m3 * self.displacement_m3

    @cached_property
    def kt_astern_ratio(self) -> float:
        """K_T,astern(0) / K_T(0): kt_astern_k0 / kt_k0, or ASTERN_KT_RATIO_DEFAULT."""
        if self.kt_astern_k0 is None:
            return ASTERN_KT_RATIO_DEFAULT
        return self.kt_astern_k0 / self.kt_k0

    @cached_property
    def kt_j_max(self) -> float:
        """Smallest positive advance ratio where K_T(J) = 0: the end of the curve's valid range."""
        return _first_positive_root(self.kt_k0, self.kt_k1, self.kt_k2)

    def derived(self, key: str, build: Callable[[], _T]) -> _T:
        """A value worked out from this vessel once (model constants, compiled model, steady
        and braking tables), kept on the frozen instance outside its fields under ``key``."""
        value = self.__dict__.get(key)
        if value is None:
            value = build()
            object.__setattr__(self, key, value)
        return value  # type: ignore[no-any-return]

    def scaled(self, lam: float, name: str | None = None) -> Vessel:
        """Froude-scale by 1:lam (lam > 1 gives a smaller model); non-dimensional terms kept."""
        if not lam > 0.0:
            raise ValueError(f"scale lam must be > 0, got {lam!r}")
        s = math.sqrt(lam)
        length = ("lpp_m", "beam_m", "draft_m", "x_g_m", "prop_diameter_m", "rudder_span_m",
                  "wind_loa_m", "wind_perimeter_m", "wind_centroid_from_bow_m")
        area = ("rudder_area_m2", "wind_area_frontal_m2", "wind_area_lateral_m2",
                "wind_area_superstructure_m2")
        changes: dict[str, Any] = {k: getattr(self, k) / lam for k in length}
        changes.update({k: getattr(self, k) / lam**2 for k in area})
        changes["displacement_m3"] = self.displacement_m3 / lam**3
        changes["service_speed_mps"] = self.service_speed_mps / s
        changes["prop_time_constant_s"] = self.prop_time_constant_s / s
        changes["rudder_rate_max_rad_s"] = self.rudder_rate_max_rad_s * s  # rad per (time / √λ)
        changes["n_min_rps"] = self.n_min_rps * s
        changes["n_max_rps"] = self.n_max_rps * s
        changes["n_rate_max_rps_s"] = self.n_rate_max_rps_s * lam  # rev/s ×√λ per s ÷√λ
        ratio = f"1:{lam:g}" if lam >= 1.0 else f"{1.0 / lam:g}:1"
        changes["name"] = name if name is not None else f"{self.name}_scaled_{ratio}"
        scaled_keys = set(changes) - {"name"}
        changes["sources"] = {
            k: (f"Froude-scaled {ratio} from {self.name}: {v}" if k in scaled_keys else v)
            for k, v in self.sources.items()
        }
        return replace(self, **changes)


def _first_positive_root(k0: float, k1: float, k2: float) -> float:
    """Smallest J > 0 with k0 + k1 J + k2 J² = 0, or +inf when the curve never reaches zero."""
    roots: list[float] = []
    if abs(k2) < 1e-15:
        if k1 < 0.0:
            roots.append(-k0 / k1)
    else:
        disc = k1 * k1 - 4.0 * k2 * k0
        if disc >= 0.0:
            sq = math.sqrt(disc)
            roots.extend(((-k1 - sq) / (2.0 * k2), (-k1 + sq) / (2.0 * k2)))
    positive = [j for j in roots if j > 0.0]
    return min(positive) if positive else math.inf


# ------------------------------------------------------------------------------------------
# File schema: field -> (section, key in file, kind, lower bound, upper bound, file->SI factor)
# Bounds are inclusive; None means unbounded. "open_lo" marks a strict lower bound (> lo).
@dataclass(frozen=True)
class _Spec:
    field: str
    section: str
    key: str
    kind: str  # "float", "int", "bool", "str"
    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    factor: float = 1.0
    required: bool = True


def _f(fld: str, section: str, lo: float | None = None, hi: float | None = None,
       *, open_lo: bool = False, key: str | None = None, factor: float = 1.0,
       kind: str = "float", required: bool = True) -> _Spec:
    return _Spec(fld, section, key or fld, kind, lo, hi, open_lo, factor, required)


_POS: dict[str, Any] = {"lo": 0.0, "open_lo": True}

_SCHEMA: tuple[_Spec, ...] = (
    _f("lpp_m", "particulars", **_POS),
    _f("beam_m", "particulars", **_POS),
    _f("draft_m", "particulars", **_POS),
    _f("displacement_m3", "particulars", **_POS),
    _f("x_g_m", "particulars"),
    _f("cb", "particulars", 0.3, 1.0),
    _f("rho_kg_m3", "particulars", 900.0, 1100.0),
    _f("kzz_over_lpp", "particulars", 0.1, 0.5),
    _f("mx_nd", "added_mass", 0.0, 1.0),
    _f("my_nd", "added_mass", 0.0, 2.0),
    _f("jz_nd", "added_mass", 0.0, 1.0),
    _f("r0_nd", "hull", 0.0, 1.0),
    *(_f(k, "hull", -20.0, 20.0) for k in (
        "xvv_nd", "xvr_nd", "xrr_nd", "xvvvv_nd",
        "yv_nd", "yr_nd", "yvvv_nd", "yvvr_nd", "yvrr_nd", "yrrr_nd",
        "nv_nd", "nr_nd", "nvvv_nd", "nvvr_nd", "nvrr_nd", "nrrr_nd")),
    _f("n_propellers", "propeller", 1, 4, kind="int"),
    _f("prop_diameter_m", "propeller", **_POS),
    _f("kt_k0", "propeller", 0.0, 2.0, open_lo=True),
    _f("kt_k1", "propeller", -5.0, 5.0),
    _f("kt_k2", "propeller", -5.0, 5.0),
    _f("kq_k0", "propeller", 0.0, 1.0, open_lo=True, required=False),
    _f("kq_k1", "propeller", -1.0, 1.0, required=False),
    _f("kq_k2", "propeller", -1.0, 1.0, required=False),
    _f("kt_astern_k0", "propeller", 0.0, 2.0, open_lo=True, required=False),
    _f("t_p", "propeller", 0.0, 0.9),
    _f("w_p0", "propeller", 0.0, 0.9),
    _f("x_p_nd", "propeller", -1.0, 1.0),
    _f("n_rudders", "rudder", 1, 4, kind="int"),
    _f("rudder_area_m2", "rudder", **_POS),
    _f("rudder_span_m", "rudder", **_POS),
    _f("t_r", "rudder", 0.0, 0.9),
    _f("a_h", "rudder", 0.0, 2.0),
    _f("x_h_nd", "rudder", -1.0, 1.0),
    _f("x_r_nd", "rudder", -1.0, 0.0),
    _f("f_alpha", "rudder", 0.0, 10.0, open_lo=True),
    _f("epsilon", "rudder", 0.0, 3.0, open_lo=True),
    _f("kappa", "rudder", 0.0, 2.0),
    _f("l_r_nd", "rudder", -3.0, 3.0),
    _f("gamma_r_minus", "rudder", 0.0, 2.0),
    _f("gamma_r_plus", "rudder", 0.0, 2.0),
    _f("rho_air_kg_m3", "wind", 0.5, 2.0),
    _f("wind_loa_m", "wind", **_POS),
    _f("wind_area_frontal_m2", "wind", 0.0),
    _f("wind_area_lateral_m2", "wind", 0.0),
    _f("wind_area_superstructure_m2", "wind", 0.0),
    _f("wind_perimeter_m", "wind", 0.0),
    _f("wind_centroid_from_bow_m", "wind", 0.0),
    _f("wind_mast_groups", "wind", 0, 20, kind="int"),
    _f("rudder_max_rad", "actuators", 0.0, 90.0, open_lo=True, key="rudder_max_deg",
       factor=_DEG),
    _f("rudder_rate_max_rad_s", "actuators", 0.0, 180.0, open_lo=True,
       key="rudder_rate_max_deg_s", factor=_DEG),
    _f("n_min_rps", "actuators", -1000.0, 1000.0),
    _f("n_max_rps", "actuators", **_POS),
    _f("n_rate_max_rps_s", "actuators", **_POS),
    _f("prop_time_constant_s", "actuators", 0.0, 1000.0),
    _f("service_speed_mps", "actuators", **_POS),
    _f("reverse_allowed", "actuators", kind="bool", required=False),
)

_SPECS_BY_SECTION: dict[str, dict[str, _Spec]] = {}
for _s in _SCHEMA:
    _SPECS_BY_SECTION.setdefault(_s.section, {})[_s.key] = _s
_META_KEYS = {"name", "description"}


def _fail(path: Path | str, key: str, rule: str) -> VesselFileError:
    return VesselFileError(f"{path}: {key}: {rule}")


def _check_value(path: Path | str, dotted: str, spec: _Spec, raw: Any) -> Any:
    """Type- and range-check one raw value; return it converted to SI."""
    if spec.kind == "bool":
        if not isinstance(raw, bool):
            raise _fail(path, dotted, f"must be a boolean, got {type(raw).__name__}")
        return raw
    if spec.kind == "int":
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise _fail(path, dotted, f"must be an integer, got {type(raw).__name__}")
    elif isinstance(raw, bool) or not isinstance(raw, int | float):
        raise _fail(path, dotted, f"must be a number, got {type(raw).__name__}")
    try:
        as_float = float(raw)  # also for an int key: the range messages format with :g
    except OverflowError:  # tomllib reads integers of any size
        raise _fail(path, dotted, "out of range: an integer beyond float range") from None
    if not math.isfinite(as_float):
        raise _fail(path, dotted, "must be finite")
    value: float = raw if spec.kind == "int" else as_float
    if spec.lo is not None and (value <= spec.lo if spec.open_lo else value < spec.lo):
        op = ">" if spec.open_lo else ">="
        raise _fail(path, dotted, f"out of range: must be {op} {spec.lo:g}, got {value:g}")
    if spec.hi is not None and value > spec.hi:
        raise _fail(path, dotted, f"out of range: must be <= {spec.hi:g}, got {value:g}")
    return value * spec.factor if spec.kind == "float" else value


def vessel_from_document(doc: dict[str, Any], path: Path | str = "<vessel>") -> Vessel:
    """Validate a parsed vessel document and build the Vessel (errors name file and key)."""
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for key in doc:
        if key not in _SPECS_BY_SECTION and key not in _META_KEYS:
            raise _fail(path, key, "unknown key")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise _fail(path, "name", "missing" if name is None else "must be a non-empty string")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise _fail(path, "description", "must be a string")
    for section, specs in _SPECS_BY_SECTION.items():
        table = doc.get(section)
        if table is None:
            raise _fail(path, section, "missing table")
        if not isinstance(table, dict):
            raise _fail(path, section, "must be a table")
        for key in table:
            if key not in specs:
                raise _fail(path, f"{section}.{key}", "unknown key")
        for key, spec in specs.items():
            dotted = f"{section}.{key}"
            entry = table.get(key)
            if entry is None:
                if spec.required:
                    raise _fail(path, dotted, "missing")
                continue
            if not isinstance(entry, dict):
                raise _fail(path, dotted, "must be an inline table {value, source}")
            extra = set(entry) - {"value", "source"}
            if extra:
                raise _fail(path, f"{dotted}.{sorted(extra)[0]}", "unknown key")
            if "value" not in entry:
                raise _fail(path, f"{dotted}.value", "missing")
            source = entry.get("source")
            if not isinstance(source, str) or not source.strip():
                raise _fail(path, f"{dotted}.source", "missing" if source is None
                            else "must be a non-empty string")
            values[spec.field] = _check_value(path, dotted, spec, entry["value"])
            sources[spec.field] = source
    _check_consistency(path, values)
    return Vessel(name=name, description=description, sources=sources, **values)


def _check_consistency(path: Path | str, v: dict[str, Any]) -> None:
    """Cross-field rules: the K_Q fit is all or nothing; the n range is ordered and forward."""
    kq = [k for k in ("kq_k0", "kq_k1", "kq_k2") if k in v]
    if kq and len(kq) != 3:
        missing = sorted({"kq_k0", "kq_k1", "kq_k2"} - set(kq))[0]
        raise _fail(path, f"propeller.{missing}", "missing (K_Q fit needs kq_k0, kq_k1, kq_k2)")
    if v["n_min_rps"] < 0.0 and not v.get("reverse_allowed", False):
        raise _fail(path, "actuators.n_min_rps",
                    f"out of range: must be >= 0 unless reverse_allowed, got {v['n_min_rps']:g}")
    if v["n_min_rps"] >= v["n_max_rps"]:
        raise _fail(path, "actuators.n_min_rps",
                    f"out of range: must be < n_max_rps ({v['n_max_rps']:g})")
    if v["rudder_span_m"] <= 0.0:  # pragma: no cover - already caught by the range rule
        raise _fail(path, "rudder.rudder_span_m", "must be > 0")


def load_vessel(name_or_path: str | Path) -> Vessel:
    """Load a vessel by package name (mpc/vessels/NAME.toml) or from a TOML file path."""
    candidate = Path(name_or_path)
    is_path = isinstance(name_or_path, Path) or candidate.suffix == ".toml" or (
        len(candidate.parts) > 1)
    path = candidate if is_path else VESSEL_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        if is_path:
            raise VesselFileError(f"{path}: file: not found")
        known = ", ".join(list_vessels()) or "none"
        raise VesselFileError(f"{name_or_path}: name: no such vessel (known: {known})")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise VesselFileError(f"{path}: file: cannot read ({exc.strerror})") from None
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise VesselFileError(f"{path}: toml: not UTF-8 text (byte {exc.start}: {exc.reason})"
                              ) from None
    except ValueError as exc:  # TOMLDecodeError, or an integer of over 4300 digits
        raise VesselFileError(f"{path}: toml: {str(exc).splitlines()[0]}") from None
    return vessel_from_document(doc, path)


def list_vessels() -> list[str]:
    """Names of the vessel files shipped with the package."""
    return sorted(p.stem for p in VESSEL_DIR.glob("*.toml"))


def vessel_to_document(vessel: Vessel, default_source: str = "unspecified") -> dict[str, Any]:
    """Inverse of the loader: a TOML-ready document (degrees at the edge) with every source."""
    doc: dict[str, Any] = {"name": vessel.name}
    if vessel.description:
        doc["description"] = vessel.description
    for spec in _SCHEMA:
        value = getattr(vessel, spec.field)
        if value is None or (spec.field == "reverse_allowed" and not value):
            continue
        if spec.kind == "float":
            value = _tidy(float(value) / spec.factor)
        doc.setdefault(spec.section, {})[spec.key] = {
            "value": value,
            "source": vessel.sources.get(spec.field, default_source),
        }
    return doc


def _tidy(x: float) -> float:
    """Round to 10 significant digits so that written files read cleanly."""
    return float(f"{x:.10g}")


FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Vessel))
