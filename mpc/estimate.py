"""Estimate a complete MMG vessel from its particulars with published empirical methods.

For a hull that has never been tank-tested. Every value of the result carries its source:
- added masses: m_x = 0.05 m (Clarke et al. 1983); m_y, J_z from Zhou et al. (1983)
  regressions, as compiled in Sukas, Kinaci & Bal (2019) "Theoretical background and
  application of MANSIM for ship maneuvering simulations", Ocean Eng. 192:106239 (MANSIM);
- hull derivatives in MMG-standard cubic form: Yoshimura & Masumoto (2012) "Hydrodynamic
  database and manoeuvring prediction method with medium high-speed merchant ships and
  fishing vessels", MARSIM 2012 (linear N'_v, N'_r as Kijima et al. 1990), via MANSIM;
- resistance R'_0: ITTC-1957 friction line, Watanabe form factor, Denny-Mumford wetted
  surface (no wave resistance: low for Fn > 0.2, see docs/ship-model.md);
- propeller: Wageningen B-series K_T, K_Q polynomials (Oosterveld & van Oossanen 1975;
  coefficients of Bernitsas, Ray & Kinley 1981, Table 1, Rn = 2e6) fitted by a quadratic in J;
  wake w_P0 by Taylor's formulas, thrust deduction by Holtrop (1984, twin screw) or
  Schoenherr's t = 0.6 w (single screw);
- rudder-hull interaction: t_R, l'_R, γ_R, κ from Yoshimura & Masumoto (2012), a_H from
  Quadvlieg (2013), x'_H from Aoki et al. (2006), ε from Kijima et al. (1990) (single screw),
  all via MANSIM; rudder lift slope f_α from Fujii's formula 6.13Λ/(Λ + 2.25);
- wind areas: a simple box-and-superstructure estimate (stated assumptions);
- astern (``reverse=True``): reverse_allowed, n_min_rps = −astern_n_fraction · n_max and
  kt_astern_k0 = astern_kt_ratio · kt_k0 (stated assumptions, docs/ship-model.md "Astern").
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mpc.mmg import derivatives
from mpc.vessel import (
    ASTERN_KT_RATIO_DEFAULT,
    Vessel,
    vessel_from_document,
    vessel_to_document,
)

__all__ = [
    "HullParticulars",
    "bseries_kt_kq",
    "estimate_vessel",
    "fit_bseries_quadratic",
    "vessel_file_text",
    "write_vessel_file",
]

_MANSIM = "via Sukas, Kinaci & Bal 2019 (MANSIM, Ocean Eng. 192:106239)"
_YM2012 = f"Yoshimura & Masumoto 2012 regression, {_MANSIM}"
_ASSUME = "assumption"
_NU_SEA = 1.19e-6  # kinematic viscosity of sea water at 15 °C, m²/s (ITTC 7.5-02-01-03)


@dataclass(frozen=True)
class HullParticulars:
    """What a user knows about a hull; None means "estimate it" (the source says how)."""

    name: str
    lpp_m: float
    beam_m: float
    draft_m: float
    cb: float
    service_speed_mps: float
    displacement_m3: float | None = None
    x_g_m: float = 0.0
    kzz_over_lpp: float = 0.25
    rho_kg_m3: float = 1025.0
    n_propellers: int = 1
    prop_diameter_m: float | None = None
    pitch_ratio: float = 0.8
    blade_area_ratio: float = 0.55
    n_blades: int = 4
    x_p_nd: float = -0.5
    n_rudders: int = 1
    rudder_area_m2: float | None = None  # per rudder
    rudder_span_m: float | None = None
    depth_m: float | None = None
    superstructure_height_m: float | None = None
    rudder_max_deg: float = 35.0
    rudder_rate_max_deg_s: float = 2.32
    n_max_rps: float | None = None
    n_max_margin: float = 1.3
    n_rate_max_rps_s: float | None = None
    prop_time_constant_s: float = 0.0
    reverse: bool = False  # the drive can go astern: n_min < 0 (docs/ship-model.md "Astern")
    astern_n_fraction: float = 0.6  # |n_min| / n_max when reverse (assumption)
    astern_kt_ratio: float = ASTERN_KT_RATIO_DEFAULT  # K_T,astern(0) / K_T(0) when reverse
    description: str = ""
    notes: tuple[tuple[str, str], ...] = ()  # (field, source) overrides for user-given values

    def __post_init__(self) -> None:
        """Refuse particulars outside what the regressions can be asked about."""
        positive = ("lpp_m", "beam_m", "draft_m", "service_speed_mps")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        if not 0.3 <= self.cb <= 1.0:
            raise ValueError(f"cb: out of range: must be in [0.3, 1.0], got {self.cb!r}")
        for name in ("displacement_m3", "prop_diameter_m", "rudder_area_m2", "rudder_span_m",
                     "depth_m", "superstructure_height_m", "n_max_rps", "n_rate_max_rps_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        if self.n_propellers not in (1, 2, 3, 4) or self.n_rudders not in (1, 2, 3, 4):
            raise ValueError("n_propellers, n_rudders: must be 1..4")
        if not 0.5 <= self.pitch_ratio <= 1.4:
            raise ValueError(f"pitch_ratio: out of the B-series range [0.5, 1.4], got "
                             f"{self.pitch_ratio!r}")
        if not 0.3 <= self.blade_area_ratio <= 1.05:
            raise ValueError(f"blade_area_ratio: out of the B-series range [0.3, 1.05], got "
                             f"{self.blade_area_ratio!r}")
        if not 2 <= self.n_blades <= 7:
            raise ValueError(f"n_blades: out of the B-series range 2..7, got {self.n_blades!r}")
        for name in ("astern_n_fraction", "astern_kt_ratio"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value <= 1.0):
                raise ValueError(f"{name}: must be in (0, 1], got {value!r}")


# ------------------------------------------------------------------------------------------
# Wageningen B-series polynomials, Bernitsas, Ray & Kinley (1981) Table 1 (Rn = 2e6):
# K = Σ C (J^s)(P/D)^t (AE/A0)^u Z^v, rows (C, s, t, u, v).
_KT_TERMS = (
    (0.00880496, 0, 0, 0, 0), (-0.204554, 1, 0, 0, 0), (0.166351, 0, 1, 0, 0),
    (0.158114, 0, 2, 0, 0), (-0.147581, 2, 0, 1, 0), (-0.481497, 1, 1, 1, 0),
    (0.415437, 0, 2, 1, 0), (0.0144043, 0, 0, 0, 1), (-0.0530054, 2, 0, 0, 1),
    (0.0143481, 0, 1, 0, 1), (0.0606826, 1, 1, 0, 1), (-0.0125894, 0, 0, 1, 1),
    (0.0109689, 1, 0, 1, 1), (-0.133698, 0, 3, 0, 0), (0.00638407, 0, 6, 0, 0),
    (-0.00132718, 2, 6, 0, 0), (0.168496, 3, 0, 1, 0), (-0.0507214, 0, 0, 2, 0),
    (0.0854559, 2, 0, 2, 0), (-0.0504475, 3, 0, 2, 0), (0.010465, 1, 6, 2, 0),
    (-0.00648272, 2, 6, 2, 0), (-0.00841728, 0, 3, 0, 1), (0.0168424, 1, 3, 0, 1),
    (-0.00102296, 3, 3, 0, 1), (-0.0317791, 0, 3, 1, 1), (0.018604, 1, 0, 2, 1),
    (-0.00410798, 0, 2, 2, 1), (-0.000606848, 0, 0, 0, 2), (-0.0049819, 1, 0, 0, 2),
    (0.0025983, 2, 0, 0, 2), (-0.000560528, 3, 0, 0, 2), (-0.00163652, 1, 2, 1, 2),
    (-0.000328787, 1, 6, 1, 2), (0.000116502, 2, 6, 1, 2), (0.000690904, 0, 0, 1, 2),
    (0.00421749, 0, 3, 1, 2), (0.0000565229, 3, 6, 2, 2), (-0.00146564, 0, 3, 2, 2),
)
_KQ_TERMS = (
    (0.00379368, 0, 0, 0, 0), (0.00886523, 2, 0, 0, 0), (-0.032241, 1, 1, 0, 0),
    (0.00344778, 0, 2, 0, 0), (-0.0408811, 0, 1, 1, 0), (-0.108009, 1, 1, 1, 0),
    (-0.0885381, 2, 1, 1, 0), (0.188561, 0, 2, 1, 0), (-0.00370871, 1, 0, 0, 1),
    (0.00513696, 0, 1, 0, 1), (0.0209449, 1, 1, 0, 1), (0.00474319, 2, 1, 0, 1),
    (-0.00723408, 2, 0, 1, 1), (0.00438388, 1, 1, 1, 1), (-0.0269403, 0, 2, 1, 1),
    (0.0558082, 3, 0, 1, 0), (0.0161886, 0, 3, 1, 0), (0.00318086, 1, 3, 1, 0),
    (0.015896, 0, 0, 2, 0), (0.0471729, 1, 0, 2, 0), (0.0196283, 3, 0, 2, 0),
    (-0.0502782, 0, 1, 2, 0), (-0.030055, 3, 1, 2, 0), (0.0417122, 2, 2, 2, 0),
    (-0.0397722, 0, 3, 2, 0), (-0.00350024, 0, 6, 2, 0), (-0.0106854, 3, 0, 0, 1),
    (0.00110903, 3, 3, 0, 1), (-0.000313912, 0, 6, 0, 1), (0.0035985, 3, 0, 1, 1),
    (-0.00142121, 0, 6, 1, 1), (-0.00383637, 1, 0, 2, 1), (0.0126803, 0, 2, 2, 1),
    (-0.00318278, 2, 3, 2, 1), (0.00334268, 0, 6, 2, 1), (-0.00183491, 1, 1, 0, 2),
    (0.000112451, 3, 2, 0, 2), (-0.0000297228, 3, 6, 0, 2), (0.000269551, 1, 0, 1, 2),
    (0.00083265, 2, 0, 1, 2), (0.00155334, 0, 2, 1, 2), (0.000302683, 0, 6, 1, 2),
    (-0.0001843, 0, 0, 2, 2), (-0.000425399, 0, 3, 2, 2), (0.0000869243, 3, 3, 2, 2),
    (-0.0004659, 0, 6, 2, 2), (0.0000554194, 1, 6, 2, 2),
)


def bseries_kt_kq(j: np.ndarray, pitch_ratio: float, blade_area_ratio: float,
                  n_blades: int) -> tuple[np.ndarray, np.ndarray]:
    """Open-water K_T(J) and K_Q(J) of a Wageningen B-series propeller."""
    j = np.asarray(j, dtype=float)

    def poly(terms: tuple[tuple[float, int, int, int, int], ...]) -> np.ndarray:
        out = np.zeros_like(j)
        for c, s, t, u, v in terms:
            out += c * j**s * pitch_ratio**t * blade_area_ratio**u * float(n_blades) ** v
        return out

    return poly(_KT_TERMS), poly(_KQ_TERMS)


def fit_bseries_quadratic(pitch_ratio: float, blade_area_ratio: float,
                          n_blades: int) -> tuple[tuple[float, float, float],
                                                  tuple[float, float, float], float]:
    """Least-squares quadratics (k0, k1, k2) for K_T and K_Q over 0 ≤ J ≤ J(K_T = 0)."""
    grid = np.linspace(0.0, 2.0, 2001)
    kt, _ = bseries_kt_kq(grid, pitch_ratio, blade_area_ratio, n_blades)
    neg = np.nonzero(kt <= 0.0)[0]
    j_zero = float(grid[neg[0]]) if neg.size else 2.0
    j = np.linspace(0.0, j_zero, 200)
    kt, kq = bseries_kt_kq(j, pitch_ratio, blade_area_ratio, n_blades)
    basis = np.column_stack([np.ones_like(j), j, j * j])
    kt_c = np.linalg.lstsq(basis, kt, rcond=None)[0]
    kq_c = np.linalg.lstsq(basis, kq, rcond=None)[0]
    return (tuple(float(c) for c in kt_c), tuple(float(c) for c in kq_c),  # type: ignore[return-value]
            j_zero)


# ------------------------------------------------------------------------------------------
def _round(x: float, sig: int = 4) -> float:
    """Round to sig significant digits: estimates are not worth more."""
    if x == 0.0 or not math.isfinite(x):
        return x
    return float(f"{x:.{sig}g}")


class _Estimate:
    """The values estimated so far, each with its source, in the order they were found."""

    def __init__(self) -> None:
        self.val: dict[str, float | int | bool] = {}
        self.src: dict[str, str] = {}

    def put(self, name: str, value: float | int | bool, source: str, sig: int = 4) -> None:
        """Record one value (a float rounded to `sig` significant digits) and its source."""
        self.val[name] = _round(value, sig) if isinstance(value, float) else value
        self.src[name] = source

    def num(self, name: str) -> float:
        """A value found earlier, as a float."""
        return float(self.val[name])


_GIVEN = "given particular"


def estimate_vessel(p: HullParticulars) -> Vessel:
    """Build a complete Vessel (every value sourced) from particulars by empirical methods."""
    e = _Estimate()
    _particulars(e, p)
    _added_masses(e, p)
    _resistance(e, p)
    _hull_derivatives(e, p)
    _propeller(e, p)
    _rudder(e, p)
    _wind(e, p)
    _actuators(e, p)
    vessel = _first_vessel(e, p)
    vessel = _propeller_limits(vessel, p, e.num("kt_k0"))
    # Round trip through the file schema: the estimate obeys the same rules as a user's file.
    return vessel_from_document(vessel_to_document(vessel), f"<estimate {p.name}>")


def _particulars(e: _Estimate, p: HullParticulars) -> None:
    """Main dimensions, displacement, centre of gravity, inertia radius, density."""
    L, B, d, cb = p.lpp_m, p.beam_m, p.draft_m, p.cb
    e.put("lpp_m", L, _GIVEN, 8)
    e.put("beam_m", B, _GIVEN, 8)
    e.put("draft_m", d, _GIVEN, 8)
    e.put("cb", cb, _GIVEN, 8)
    if p.displacement_m3 is not None:
        e.put("displacement_m3", p.displacement_m3, _GIVEN, 8)
    else:
        e.put("displacement_m3", cb * L * B * d, "estimate: C_b L B d")
    e.put("x_g_m", p.x_g_m, _GIVEN if p.x_g_m else f"{_ASSUME}: centre of gravity at midship",
          8)
    e.put("kzz_over_lpp", p.kzz_over_lpp, "given (default 0.25 L_pp, Yasukawa & Yoshimura 2015)")
    e.put("rho_kg_m3", p.rho_kg_m3, "given (default 1025 kg/m3 sea water)", 8)


def _added_masses(e: _Estimate, p: HullParticulars) -> None:
    """Clarke et al. (1983) m_x = 0.05 m; Zhou et al. (1983) m_y, J_z."""
    L, B, d, cb = p.lpp_m, p.beam_m, p.draft_m, p.cb
    m_nd = e.num("displacement_m3") / (0.5 * L * L * d)  # m' = m / (½ρL²d)
    lb, tb = L / B, d / B
    my_over_m = (0.882 - 0.54 * cb * (1.0 - 1.6 * tb) - 0.156 * (1.0 - 0.673 * cb) * lb
                 + 0.826 * tb * lb * (1.0 - 0.678 * tb) - 0.638 * cb * tb * lb
                 * (1.0 - 0.669 * tb))
    jz_over_ml2 = (0.01 * (33.0 - 76.85 * cb * (1.0 - 0.784 * cb) + 3.43 * lb
                           * (1.0 - 0.63 * cb))) ** 2
    e.put("mx_nd", 0.05 * m_nd, f"Clarke et al. 1983 (m_x = 0.05 m), {_MANSIM}")
    e.put("my_nd", my_over_m * m_nd, f"Zhou et al. 1983 regression, {_MANSIM}")
    e.put("jz_nd", jz_over_ml2 * m_nd, f"Zhou et al. 1983 regression, {_MANSIM}")


def _resistance(e: _Estimate, p: HullParticulars) -> None:
    """R'_0 = C_T S / (L d), C_T = (1 + k) C_F (ITTC-1957, Watanabe's k)."""
    L, B, d, cb = p.lpp_m, p.beam_m, p.draft_m, p.cb
    lb = L / B
    reynolds = p.service_speed_mps * L / _NU_SEA
    c_f = 0.075 / (math.log10(reynolds) - 2.0) ** 2
    k_form = -0.095 + 25.6 * cb / (lb**2 * math.sqrt(B / d))
    wetted = 1.7 * L * d + e.num("displacement_m3") / d
    e.put("r0_nd", (1.0 + k_form) * c_f * wetted / (L * d),
          "ITTC-1957 friction at service speed x (1 + k) with Watanabe's form factor, "
          "Denny-Mumford wetted surface; wave resistance not included")


def _hull_derivatives(e: _Estimate, p: HullParticulars) -> None:
    """Yoshimura & Masumoto (2012) (linear N as Kijima et al. 1990)."""
    L, B, d, cb = p.lpp_m, p.beam_m, p.draft_m, p.cb
    lb = L / B
    k = 2.0 * d / L
    cbb = cb * B / L
    put = e.put
    put("xvv_nd", 1.15 * cbb - 0.18, _YM2012)
    put("xvr_nd", e.num("my_nd") - 1.91 * cbb + 0.08, _YM2012)
    put("xrr_nd", -0.085 * cbb + 0.008, _YM2012)
    put("xvvvv_nd", -6.68 * cbb + 1.1, _YM2012)
    put("yv_nd", -(0.5 * math.pi * k + 1.4 * cbb), _YM2012 + " (= Kijima et al. 1990)")
    put("yr_nd", e.num("mx_nd") + 0.5 * cbb, _YM2012)
    put("yvvv_nd", -0.185 * lb + 0.48, _YM2012)
    put("yvvr_nd", -0.75, _YM2012)
    put("yvrr_nd", -(0.26 * (1.0 - cb) * lb + 0.11), _YM2012)
    put("yrrr_nd", -0.051, _YM2012)
    put("nv_nd", -k, _YM2012 + " (= Kijima et al. 1990)")
    put("nr_nd", -0.54 * k + k * k, "Kijima et al. 1990 regression, " + _MANSIM)
    put("nvvv_nd", -(-0.69 * cb + 0.66), _YM2012)
    put("nvvr_nd", 1.55 * cbb - 0.76, _YM2012)
    put("nvrr_nd", -0.075 * (1.0 - cb) * lb - 0.098, _YM2012)
    put("nrrr_nd", 0.25 * cbb - 0.056, _YM2012)


def _propeller(e: _Estimate, p: HullParticulars) -> None:
    """Diameter, B-series K_T/K_Q quadratics, wake and thrust deduction."""
    B, d, cb = p.beam_m, p.draft_m, p.cb
    twin = p.n_propellers >= 2
    e.put("n_propellers", p.n_propellers,
          _GIVEN + ("; modelled as an equivalent single shaft line (thrusts added, on the "
                    "centreline)" if twin else ""))
    dp = p.prop_diameter_m if p.prop_diameter_m is not None else 0.7 * d
    e.put("prop_diameter_m", dp, _GIVEN if p.prop_diameter_m is not None
          else f"{_ASSUME}: D_P = 0.7 d", 8)
    kt_c, kq_c, j0 = fit_bseries_quadratic(p.pitch_ratio, p.blade_area_ratio, p.n_blades)
    bsrc = (f"quadratic least-squares fit (0 <= J <= {j0:.3f}) to the Wageningen B{p.n_blades}-"
            f"{round(100 * p.blade_area_ratio)} series at P/D {p.pitch_ratio:g} (Oosterveld & "
            "van Oossanen 1975; Bernitsas, Ray & Kinley 1981 Table 1)")
    for name, c in zip(("kt_k0", "kt_k1", "kt_k2"), kt_c, strict=True):
        e.put(name, c, bsrc, 5)
    for name, c in zip(("kq_k0", "kq_k1", "kq_k2"), kq_c, strict=True):
        e.put(name, c, bsrc, 5)
    if twin:
        w = max(0.55 * cb - 0.20, 0.0)
        e.put("w_p0", w, "Taylor's twin-screw wake formula w = 0.55 C_b - 0.20")
        e.put("t_p", max(0.325 * cb - 0.1885 * dp / math.sqrt(B * d), 0.0),
              "Holtrop 1984 twin-screw thrust deduction t = 0.325 C_b - 0.1885 D/sqrt(B T)")
    else:
        w = max(0.5 * cb - 0.05, 0.0)
        e.put("w_p0", w, "Taylor's single-screw wake formula w = 0.5 C_b - 0.05")
        e.put("t_p", 0.6 * w, "Schoenherr's thrust deduction t = 0.6 w (streamlined rudder)")
    e.put("x_p_nd", p.x_p_nd, "given (default -0.5: propeller near the aft perpendicular)")


def _rudder(e: _Estimate, p: HullParticulars) -> None:
    """Rudder area and span, lift slope, and the rudder-hull interaction coefficients."""
    L, B, d, cb = p.lpp_m, p.beam_m, p.draft_m, p.cb
    cbb = cb * B / L
    put = e.put
    put("n_rudders", p.n_rudders,
        _GIVEN + ("; modelled as an equivalent single rudder (normal forces added, on the "
                  "centreline), each rudder behind one propeller" if p.n_rudders >= 2 else ""))
    area = p.rudder_area_m2 if p.rudder_area_m2 is not None else L * d / 60.0 / p.n_rudders
    put("rudder_area_m2", area, _GIVEN if p.rudder_area_m2 is not None
        else f"{_ASSUME}: total movable area L d / 60 (DNV guidance minimum order)", 8)
    span = p.rudder_span_m if p.rudder_span_m is not None else math.sqrt(1.5 * area)
    put("rudder_span_m", span, _GIVEN if p.rudder_span_m is not None
        else f"{_ASSUME}: aspect ratio 1.5 (span = sqrt(1.5 A_R))", 8)
    aspect = span * span / area
    put("f_alpha", 6.13 * aspect / (aspect + 2.25),
        f"Fujii's formula 6.13 L/(L + 2.25) with rudder aspect ratio L = {aspect:.3g}")
    put("t_r", 0.39, _YM2012)
    put("a_h", 0.627 * cb - 0.153, f"Quadvlieg 2013, {_MANSIM}")
    put("x_h_nd", -0.45, f"Aoki et al. 2006, {_MANSIM}")
    put("x_r_nd", -0.5, "Yasukawa & Yoshimura 2015 (x_R ~ -0.5 L)")
    if p.n_propellers >= 2:
        put("epsilon", 1.0, f"{_ASSUME}: twin-screw rudders behind open propellers see the "
            "propeller wake, (1 - w_R) = (1 - w_P)")
    else:
        eps = -156.5 * cbb**2 + 41.6 * cbb - 1.76
        put("epsilon", min(max(eps, 0.5), 1.5),
            f"Kijima et al. 1990 regression (clipped to [0.5, 1.5]), {_MANSIM}")
    put("kappa", 0.55 - 0.8 * cbb, _YM2012)
    put("l_r_nd", -0.9, _YM2012)
    gamma = 2.06 * cbb + 0.14
    put("gamma_r_minus", gamma, _YM2012 + " (same for both signs of beta_R)")
    put("gamma_r_plus", gamma, _YM2012 + " (same for both signs of beta_R)")


def _wind(e: _Estimate, p: HullParticulars) -> None:
    """Hull box above water plus a superstructure block (stated assumptions)."""
    L, B, d = p.lpp_m, p.beam_m, p.draft_m
    depth = p.depth_m if p.depth_m is not None else 2.0 * d
    freeboard = max(depth - d, 0.0)
    h_ss = p.superstructure_height_m if p.superstructure_height_m is not None else 0.05 * L
    l_ss = 0.3 * L
    a_ss = l_ss * h_ss
    a_lat = L * freeboard + a_ss
    wsrc = (f"estimate ({_ASSUME}): hull freeboard {freeboard:.3g} m (depth "
            f"{'given' if p.depth_m is not None else '2 d'}) plus a superstructure 0.3 L long, "
            f"{h_ss:.3g} m high")
    put = e.put
    put("rho_air_kg_m3", 1.224, "Fossen MSS isherwood72.m (air at 20 C)")
    put("wind_loa_m", L, f"{_ASSUME}: L_oa taken equal to L_pp", 8)
    put("wind_area_frontal_m2", B * freeboard + 0.8 * B * h_ss, wsrc)
    put("wind_area_lateral_m2", a_lat, wsrc)
    put("wind_area_superstructure_m2", a_ss, wsrc)
    put("wind_perimeter_m", L + 2.0 * (freeboard + h_ss), wsrc)
    put("wind_centroid_from_bow_m", (L * freeboard * 0.5 * L + a_ss * 0.4 * L) / a_lat
        if a_lat > 0 else 0.5 * L, wsrc + ", superstructure centred 0.4 L from the bow")
    put("wind_mast_groups", 1, f"{_ASSUME}: one mast group")


def _actuators(e: _Estimate, p: HullParticulars) -> None:
    """Rudder and propeller limits as given; n_max waits until the hull can be evaluated."""
    put = e.put
    put("rudder_max_deg", p.rudder_max_deg, "given", 8)
    put("rudder_rate_max_deg_s", p.rudder_rate_max_deg_s,
        "given (default 2.32 deg/s: SOLAS 35 deg to 30 deg other side in 28 s)", 8)
    put("n_min_rps", 0.0, f"{_ASSUME}: no reverse thrust")
    put("service_speed_mps", p.service_speed_mps, "given", 8)
    put("prop_time_constant_s", p.prop_time_constant_s, "given (default 0: rate limit only)")
    put("n_max_rps", 1.0, "placeholder")  # replaced in _propeller_limits
    put("n_rate_max_rps_s", 1.0, "placeholder")


def _first_vessel(e: _Estimate, p: HullParticulars) -> Vessel:
    """The Vessel of the values so far (the user's notes override sources; degrees to rad)."""
    for name, source in p.notes:
        if name in e.src:
            e.src[name] = source
    deg = {"rudder_max_deg": "rudder_max_rad", "rudder_rate_max_deg_s": "rudder_rate_max_rad_s"}
    fields_: dict[str, object] = {}
    sources: dict[str, str] = {}
    for name, value in e.val.items():
        target = deg.get(name, name)
        fields_[target] = math.radians(float(value)) if name in deg else value
        sources[target] = e.src[name]
    return Vessel(name=p.name, description=p.description, sources=sources,
                  **fields_)  # type: ignore[arg-type]


def _propeller_limits(vessel: Vessel, p: HullParticulars, kt_k0: float) -> Vessel:
    """n_max (a margin over the rev/s that holds the service speed), its rate, and astern."""
    n_service = _service_n_rps(vessel)
    changes: dict[str, object] = {}
    new_sources = dict(vessel.sources)
    if p.n_max_rps is not None:
        changes["n_max_rps"] = p.n_max_rps
        new_sources["n_max_rps"] = "given"
    else:
        changes["n_max_rps"] = _round(p.n_max_margin * n_service, 3)
        new_sources["n_max_rps"] = (f"estimate: {p.n_max_margin:g} x the {n_service:.4g} rev/s "
                                    "that holds the service speed in calm water (this model)")
    n_max = float(changes["n_max_rps"])  # type: ignore[arg-type]
    if p.n_rate_max_rps_s is not None:
        changes["n_rate_max_rps_s"] = p.n_rate_max_rps_s
        new_sources["n_rate_max_rps_s"] = "given"
    else:
        changes["n_rate_max_rps_s"] = _round(n_max / 20.0, 3)
        new_sources["n_rate_max_rps_s"] = f"{_ASSUME}: 0 to n_max in 20 s"
    if p.reverse:
        # Astern (docs/ship-model.md "Astern"): full astern a fraction of n_max, and the astern
        # bollard K_T a fraction of the ahead one. Both are assumptions without 4-quadrant data.
        changes["reverse_allowed"] = True
        new_sources["reverse_allowed"] = (
            "given (the drive goes astern); astern thrust model of mpc.mmg (docs/ship-model.md, "
            "Astern): second-quadrant thrust at the constant astern bollard coefficient, IMO "
            "MSC/Circ.1053 Annex App. 3 para 3.2")
        changes["n_min_rps"] = _round(-p.astern_n_fraction * n_max, 4)
        new_sources["n_min_rps"] = (f"{_ASSUME}: full astern -{p.astern_n_fraction:g} n_max "
                                    f"({p.astern_n_fraction * n_max / n_service:.2f} x the "
                                    f"{n_service:.4g} rev/s service rev/s)")
        changes["kt_astern_k0"] = _round(p.astern_kt_ratio * kt_k0, 6)
        new_sources["kt_astern_k0"] = (
            f"{_ASSUME}: K_T,astern(0) = {p.astern_kt_ratio:g} K_T(0) ({p.astern_kt_ratio:g} x "
            "kt_k0), the low end of the usual 0.6-0.7 for an FPP astern bollard (docs/ship-model"
            ".md, Astern)")
    for name, source in p.notes:
        if name in ("n_max_rps", "n_rate_max_rps_s", "n_min_rps", "reverse_allowed",
                    "kt_astern_k0"):
            new_sources[name] = source
    return replace(vessel, sources=new_sources, **changes)  # type: ignore[arg-type]


def _service_n_rps(vessel: Vessel) -> float:
    """Rev/s holding the service speed straight ahead in calm water (u̇ = 0)."""
    from scipy.optimize import brentq

    state = np.array([vessel.service_speed_mps, 0.0, 0.0, 0.0, 0.0, 0.0])

    def surge(n: float) -> float:
        return float(derivatives(state, n, 0.0, vessel)[0])

    hi = 1.0
    while surge(hi) < 0.0:
        hi *= 2.0
        if hi > 1e5:
            raise ValueError(f"{vessel.name}: service speed cannot be held at any rev/s")
    return float(brentq(surge, 0.0, hi, xtol=1e-10))


def _toml_scalar(value: object) -> str:
    """One TOML scalar (string, bool, int or float)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write non-finite value {value!r}")
        text = repr(value)
        return text if any(ch in text for ch in ".en") else text + ".0"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def vessel_file_text(vessel: Vessel, header: str = "") -> str:
    """The vessel as TOML text: one ``key = { value = ..., source = "..." }`` per line."""
    doc = vessel_to_document(vessel)
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines.append("# Every value is { value, source }. Angles in degrees; everything else SI.")
    for key, value in doc.items():
        if not isinstance(value, dict):
            lines.append(f"{key} = {_toml_scalar(value)}")
    for section, table in doc.items():
        if not isinstance(table, dict):
            continue
        lines.append("")
        lines.append(f"[{section}]")
        for key, entry in table.items():
            lines.append(f"{key} = {{ value = {_toml_scalar(entry['value'])}, "
                         f"source = {_toml_scalar(entry['source'])} }}")
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # never write a file the loader cannot read
    return text


def write_vessel_file(vessel: Vessel, path: Path, header: str = "") -> Path:
    """Write a vessel as a TOML vessel file (every value with its source); return the path."""
    path = Path(path)
    path.write_text(vessel_file_text(vessel, header or f"Vessel file for {vessel.name}, "
                                     "written by mpc.estimate."))
    return path
