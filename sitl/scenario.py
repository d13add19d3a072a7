"""Scenario files: the target's track, environment, start state, zone, sensors and faults.

A scenario is data (docs/evaluation.md describes the format). ``load_scenario`` parses a
TOML file once into a frozen :class:`Scenario`; any unknown, missing, mistyped or
out-of-range key raises :class:`ScenarioError` with one line naming the file and the key.
Angles are in degrees in the file (the unit is in the key's name) and in radians here.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from mpc.controllers import CONTROLLER_NAMES, setting_kinds
from mpc.guidance import GuidanceParams, Zone
from mpc.types import TRACKERS

TARGET_SOURCE_KINDS = ("ais", "radar", "mavlink")
"""Where target fixes come from; each kind has its own default rate, noise and velocity."""

FAULT_KINDS = (
    # Acted on by the simulator's devices (sitl/world.py).
    "gnss_antenna_lost", "gnss_both_lost", "gnss_degrade", "gnss_jump", "gnss_offset",
    "heading_loss", "clock_jump", "target_silent", "target_jump", "actuator_link_lost",
    "actuator_corrupt",
    "rudder_stuck", "prop_dead",
    # Acted on inside the daemon by `autopilot sim` (autopilot/sim.py).
    "gcs_silent", "controller_fault",
    # Older names, kept as aliases of the above.
    "gnss_outage", "gnss_degraded", "target_outage", "propeller_loss", "actuator_link_loss",
    "gcs_link_loss", "controller_overrun",
)
"""Fault kinds a scenario may schedule (parsed and validated here; acted on elsewhere)."""

LEG_KINDS = ("straight", "turn", "stop")


class ScenarioError(ValueError):
    """A scenario file that cannot be used: one line naming the file and the key."""


# --------------------------------------------------------------------------------------
# The parsed scenario
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class VesselSpec:
    """Which vessel files the controller and the plant use, and how the plant is perturbed."""

    controller: str
    plant: str
    plant_perturb: tuple[tuple[str, float], ...] = ()
    """(field, scale) pairs: the plant's vessel has ``field`` multiplied by ``scale``."""


@dataclass(frozen=True, slots=True)
class EnvironmentSpec:
    """Wind (meteorological: from) and current (oceanographic: towards), SI and radians."""

    wind_speed_mps: float = 0.0
    wind_from_rad: float = 0.0
    current_speed_mps: float = 0.0
    current_to_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class StartSpec:
    """Own ship at t = 0, placed relative to the target."""

    range_m: float
    angle_off_stern_rad: float = 0.0
    """Where on the circle round the target: 0 dead astern, + towards the target's port side
    (the sign of mpc.guidance.stern_angle)."""
    heading_rad: float | None = None
    """None: the target's initial course."""
    speed_mps: float | None = None
    """Surge speed; None: the target's initial speed."""
    n_rps: float | None = None
    """Propeller speed; None: the steady-state value for ``speed_mps`` in calm water."""


@dataclass(frozen=True, slots=True)
class LegSpec:
    """One leg of a target track."""

    kind: str
    duration_s: float
    speed_mps: float | None = None
    """Straight or turn: the speed to reach on this leg (at the target's accel); None: keep."""
    turn_rate_rad_s: float = 0.0
    """Turn: signed rate, + to starboard (clockwise)."""


@dataclass(frozen=True, slots=True)
class SineSpec:
    """A sinusoidal track: lateral offset A·cos(2π(t − t_peak)/P) off the base course."""

    amplitude_m: float
    period_s: float
    peak_time_s: float = 0.0


@dataclass(frozen=True, slots=True)
class TargetSpec:
    """The target's initial state and track (legs or a sinusoid)."""

    track: str
    x_m: float = 0.0
    y_m: float = 0.0
    course_rad: float = 0.0
    speed_mps: float = 0.0
    accel_mps2: float = 0.2
    legs: tuple[LegSpec, ...] = ()
    sine: SineSpec | None = None


@dataclass(frozen=True, slots=True)
class TargetSourceSpec:
    """The target sensor: kind, rate, noise and whether it reports velocity."""

    kind: str = "radar"
    rate_hz: float = 0.4
    position_sigma_m: float = 0.0
    range_sigma_m: float = 0.0
    bearing_sigma_rad: float = 0.0
    reports_velocity: bool = False
    velocity_sigma_mps: float = 0.0
    schedule: str = "fixed"
    """When reports come: ``fixed`` (every 1 / rate_hz) or ``ais-class-a`` (ITU-R M.1371
    Class A intervals by speed and turn, sitl.target.ais_class_a_interval_s)."""
    tracker: str = "singer"
    """The daemon's target tracker for this source (`mpc.tracker.TRACKERS`): its config
    ``[target] tracker``, and the evaluator's."""
    weave: bool = False
    """The tracker's forecast turned along the weave of its course (`mpc.weave`): the
    daemon's ``[target] weave``, and the evaluator's."""
    target_timeout_s: float | None = None
    """The Target failsafe's timeout the operator sets for this source (FS_TGT_TMO, at least
    three report periods either way, `mpc.tracker.track_timeout_s`); None: the daemon's
    default."""


GNSS_LATENCY_S = 0.05
"""The receivers' default delay from an epoch to its bytes: in `autopilot sim` own ship's
first navigation fix comes this long after t = 0."""


@dataclass(frozen=True, slots=True)
class GnssSpec:
    """Own-ship navigation noise (dual RTK GNSS: position, heading, velocity) and rate."""

    rate_hz: float = 5.0
    position_sigma_m: float = 0.02
    heading_sigma_rad: float = math.radians(0.2)
    velocity_sigma_mps: float = 0.02
    yaw_rate_sigma_rad_s: float = math.radians(0.05)


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """One fault to inject: at ``time_s`` for ``duration_s``, with kind-specific params."""

    time_s: float
    kind: str
    duration_s: float
    params: tuple[tuple[str, float | str | bool], ...] = ()


@dataclass(frozen=True, slots=True)
class Scenario:
    """A complete, validated scenario."""

    name: str
    source: str
    description: str
    duration_s: float
    dt_s: float
    control_period_s: float
    seed: int
    vessel: VesselSpec
    environment: EnvironmentSpec
    start: StartSpec
    target: TargetSpec
    zone: Zone
    target_source: TargetSourceSpec
    gnss: GnssSpec
    guidance: GuidanceParams
    faults: tuple[FaultSpec, ...] = ()
    snapshot_times_s: tuple[float, ...] = ()
    controller_overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = field(
        default=()
    )
    """Per-controller overrides: ((name, ((key, value), ...)), ...) from [controller.NAME]."""

    def overrides_for(self, controller_name: str) -> dict[str, Any]:
        """The scenario's overrides for one controller, as keyword arguments."""
        for name, items in self.controller_overrides:
            if name == controller_name:
                return dict(items)
        return {}


# --------------------------------------------------------------------------------------
# A small strict reader: every key is consumed once, leftovers are errors
# --------------------------------------------------------------------------------------

_MISSING = object()


class _Table:
    """A TOML table being read: typed getters, range checks, unknown-key detection."""

    def __init__(self, src: str, path: str, data: Mapping[str, Any]) -> None:
        self.src = src
        self.path = path
        self.data = dict(data)
        self.used: set[str] = set()

    def key_name(self, key: str) -> str:
        """The key as shown in messages: ``[table] key``, or ``key`` at top level."""
        return f"[{self.path}] {key}" if self.path else key

    def fail(self, key: str, rule: str) -> ScenarioError:
        """A one-line error naming the file and this key."""
        return ScenarioError(f"scenario {self.src}: {self.key_name(key)}: {rule}")

    def _raw(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                unread = [k for k in self.data if k not in self.used]
                close = difflib.get_close_matches(key, unread, n=1, cutoff=0.75)
                if close:
                    raise self.fail(close[0], f"unknown key (did you mean {key!r}?)")
                raise self.fail(key, "missing (required)")
            return default
        return self.data[key]

    def finite(self, key: str, value: int | float) -> float:
        """`value` (an int or a float) as a finite float, or fail naming the key."""
        try:
            out = float(value)
        except OverflowError:  # tomllib reads integers of any size
            raise self.fail(key, "must be a finite number, got an integer beyond float range"
                            ) from None
        if not math.isfinite(out):
            raise self.fail(key, f"must be finite, got {value!r}")
        return out

    def number(
        self, key: str, default: Any = _MISSING, *, lo: float | None = None,
        hi: float | None = None, lo_open: bool = False,
    ) -> Any:
        """A float (ints accepted), optionally bounded; ``default`` may be None."""
        value = self._raw(key, default)
        if value is None or (value is default and key not in self.data):
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"expected a number, got {value!r}")
        value = self.finite(key, value)
        if lo is not None and (value < lo or (lo_open and value == lo)):
            raise self.fail(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
        if hi is not None and value > hi:
            raise self.fail(key, f"must be <= {hi:g}, got {value:g}")
        return value

    def integer(self, key: str, default: Any = _MISSING, *, lo: int | None = None) -> Any:
        """An integer, optionally bounded below."""
        value = self._raw(key, default)
        if value is default and key not in self.data:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, got {value!r}")
        if lo is not None and value < lo:
            raise self.fail(key, f"must be >= {lo}, got {value}")
        return value

    def string(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> Any:
        """A string, optionally one of ``choices``."""
        value = self._raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {value!r}")
        if choices and value not in choices:
            raise self.fail(key, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> Any:
        """A boolean."""
        value = self._raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {value!r}")
        return value

    def table(self, key: str, *, required: bool = False) -> _Table:
        """A sub-table (empty if absent and not required)."""
        value = self._raw(key, _MISSING if required else {})
        if not isinstance(value, Mapping):
            raise self.fail(key, f"expected a table, got {value!r}")
        return _Table(self.src, f"{self.path}.{key}" if self.path else key, value)

    def array_of_tables(self, key: str) -> list[_Table]:
        """An array of tables (``[[key]]``), empty if absent."""
        value = self._raw(key, [])
        if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
            raise self.fail(key, "expected an array of tables ([[...]])")
        base = f"{self.path}.{key}" if self.path else key
        return [_Table(self.src, f"{base}[{i}]", v) for i, v in enumerate(value)]

    def numbers(self, key: str, default: Any = _MISSING, *, lo: float | None = None) -> Any:
        """A list of numbers."""
        value = self._raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, list) or any(
            isinstance(v, bool) or not isinstance(v, int | float) for v in value
        ):
            raise self.fail(key, f"expected a list of numbers, got {value!r}")
        out = tuple(self.finite(key, v) for v in value)
        if lo is not None and any(v < lo for v in out):
            raise self.fail(key, f"every value must be >= {lo:g}")
        return out

    def done(self) -> None:
        """Raise for the first key present but never read (a typo or an unsupported key)."""
        for key in self.data:
            if key not in self.used:
                raise self.fail(key, f"unknown key{_did_you_mean(key, self.used)}")


def _did_you_mean(key: str, names: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``names`` to a key not among them, or ''."""
    close = difflib.get_close_matches(key, sorted(names), n=1, cutoff=0.75)
    return f" (did you mean {close[0]!r}?)" if close else ""


# --------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------


def _vessel(t: _Table) -> VesselSpec:
    controller = t.string("controller")
    plant = t.string("plant", controller)
    perturb_t = t.table("plant_perturb")
    perturb: list[tuple[str, float]] = []
    for key in perturb_t.data:
        perturb.append((key, perturb_t.number(key, lo=0.0, lo_open=True)))
    perturb_t.done()
    t.done()
    _check_vessels(t, controller, plant, perturb)
    return VesselSpec(controller=controller, plant=plant, plant_perturb=tuple(perturb))


def _check_vessels(
    t: _Table, controller: str, plant: str, perturb: list[tuple[str, float]]
) -> None:
    """Check that the vessel files load and every perturbed field is a number of the plant's."""
    try:
        from mpc.vessel import load_vessel
    except ImportError:  # the vessel module is optional while the scenario is only parsed
        return
    vessels = {}
    for key, name in (("controller", controller), ("plant", plant)):
        try:
            vessels[key] = load_vessel(resolve_vessel_path(t.src, name))
        except (OSError, ValueError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise t.fail(key, f"cannot load vessel {name!r}: {first}") from None
    for key, _scale in perturb:
        try:
            value = _get_path(vessels["plant"], key)
        except AttributeError:
            raise t.fail(f"plant_perturb.{key}", f"not a field of vessel {plant!r}") from None
        if not isinstance(value, float):
            raise t.fail(f"plant_perturb.{key}", f"vessel field is not a real number ({value!r})")


def resolve_vessel_path(src: str, name: str) -> str:
    """A vessel name, or a path relative to the scenario file when it looks like one."""
    if name.endswith(".toml") and not Path(name).is_absolute():
        candidate = Path(src).parent / name
        if candidate.exists():
            return str(candidate)
    return name


def _get_path(obj: Any, dotted: str) -> Any:
    """``obj.a.b`` for ``"a.b"``; raises AttributeError on a missing part."""
    for part in dotted.split("."):
        names = {f.name for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj) else ()
        if part not in names:
            raise AttributeError(part)
        obj = getattr(obj, part)
    return obj


def perturb_vessel(vessel: Any, scales: tuple[tuple[str, float], ...]) -> Any:
    """A copy of a frozen vessel dataclass with the named (dotted) fields multiplied."""
    for dotted, scale in scales:
        parts = dotted.split(".")
        vessel = _replace_path(vessel, parts, scale)
    return vessel


def _replace_path(obj: Any, parts: list[str], scale: float) -> Any:
    head = parts[0]
    value = getattr(obj, head)
    new = value * scale if len(parts) == 1 else _replace_path(value, parts[1:], scale)
    return dataclasses.replace(obj, **{head: new})


def _environment(t: _Table) -> EnvironmentSpec:
    env = EnvironmentSpec(
        wind_speed_mps=t.number("wind_speed_mps", 0.0, lo=0.0, hi=80.0),
        wind_from_rad=math.radians(t.number("wind_from_deg", 0.0, lo=-360.0, hi=360.0)),
        current_speed_mps=t.number("current_speed_mps", 0.0, lo=0.0, hi=10.0),
        current_to_rad=math.radians(t.number("current_to_deg", 0.0, lo=-360.0, hi=360.0)),
    )
    t.done()
    return env


def _start(t: _Table) -> StartSpec:
    heading = t.number("heading_deg", None, lo=-360.0, hi=360.0)
    start = StartSpec(
        range_m=t.number("range_m", lo=0.0, lo_open=True),
        angle_off_stern_rad=math.radians(t.number("angle_off_stern_deg", 0.0, lo=-180.0,
                                                  hi=180.0)),
        heading_rad=None if heading is None else math.radians(heading),
        speed_mps=t.number("speed_mps", None, lo=0.0, hi=100.0),
        n_rps=t.number("n_rps", None, lo=0.0, hi=1000.0),
    )
    t.done()
    return start


def _leg(t: _Table) -> LegSpec:
    kind = t.string("kind", choices=LEG_KINDS)
    duration = t.number("duration_s", lo=0.0, lo_open=True)
    if kind == "stop":
        leg = LegSpec(kind=kind, duration_s=duration, speed_mps=0.0)
    else:
        speed = t.number("speed_mps", None, lo=0.0, hi=100.0)
        rate = 0.0
        if kind == "turn":
            rate_deg = t.number("turn_rate_deg_s", lo=-30.0, hi=30.0)
            if rate_deg == 0.0:
                raise t.fail("turn_rate_deg_s", "a turn needs a non-zero rate")
            rate = math.radians(rate_deg)
        leg = LegSpec(kind=kind, duration_s=duration, speed_mps=speed, turn_rate_rad_s=rate)
    t.done()
    return leg


def _target(t: _Table) -> TargetSpec:
    track = t.string("track", choices=("legs", "sine"))
    common = {
        "x_m": t.number("x_m", 0.0),
        "y_m": t.number("y_m", 0.0),
        "course_rad": math.radians(t.number("course_deg", 0.0, lo=-360.0, hi=360.0)),
        "speed_mps": t.number("speed_mps", lo=0.0, hi=100.0),
        "accel_mps2": t.number("accel_mps2", 0.2, lo=0.0, lo_open=True, hi=10.0),
    }
    if track == "legs":
        legs = tuple(_leg(lt) for lt in t.array_of_tables("legs"))
        if not legs:
            raise t.fail("legs", "a 'legs' track needs at least one [[target.legs]]")
        spec = TargetSpec(track=track, legs=legs, **common)
    else:
        st = t.table("sine", required=True)
        sine = SineSpec(
            amplitude_m=st.number("amplitude_m", lo=0.0),
            period_s=st.number("period_s", lo=0.0, lo_open=True),
            peak_time_s=st.number("peak_time_s", 0.0),
        )
        st.done()
        spec = TargetSpec(track=track, sine=sine, **common)
    t.done()
    return spec


def _zone(t: _Table) -> Zone:
    d1 = t.number("d1_m", lo=0.0, lo_open=True)
    d2 = t.number("d2_m", lo=0.0, lo_open=True)
    d_t = t.number("d_t_m_per_rad", 0.0, lo=0.0)
    t.done()
    if d2 >= d1:
        raise t.fail("d2_m", f"must be < d1_m ({d1:g}), got {d2:g}")
    return Zone(d1_m=d1, d2_m=d2, d_t_m_per_rad=d_t)


TARGET_SCHEDULES = ("fixed", "ais-class-a")

_SOURCE_DEFAULTS: dict[str, dict[str, float | bool]] = {
    # AIS: on the Class A schedule unless a rate_hz is given (then every 1 / rate_hz);
    # SOG/COG come with each report.
    "ais": {"rate_hz": 1.0 / 6.0, "position_sigma_m": 5.0, "range_sigma_m": 0.0,
            "bearing_sigma_deg": 0.0, "reports_velocity": True, "velocity_sigma_mps": 0.1},
    # A navigation radar's scan is 2.5 s; its error is polar (range and bearing).
    "radar": {"rate_hz": 0.4, "position_sigma_m": 0.0, "range_sigma_m": 10.0,
              "bearing_sigma_deg": 0.5, "reports_velocity": False, "velocity_sigma_mps": 0.0},
    # A cooperating target streaming its own (RTK) GNSS over MAVLink.
    "mavlink": {"rate_hz": 5.0, "position_sigma_m": 0.02, "range_sigma_m": 0.0,
                "bearing_sigma_deg": 0.0, "reports_velocity": True, "velocity_sigma_mps": 0.02},
}


def _target_source(t: _Table) -> TargetSourceSpec:
    kind = t.string("kind", "radar", choices=TARGET_SOURCE_KINDS)
    d = _SOURCE_DEFAULTS[kind]
    spec = TargetSourceSpec(
        kind=kind,
        rate_hz=t.number("rate_hz", d["rate_hz"], lo=0.0, lo_open=True, hi=100.0),
        position_sigma_m=t.number("position_sigma_m", d["position_sigma_m"], lo=0.0),
        range_sigma_m=t.number("range_sigma_m", d["range_sigma_m"], lo=0.0),
        bearing_sigma_rad=math.radians(t.number("bearing_sigma_deg", d["bearing_sigma_deg"],
                                                lo=0.0, hi=45.0)),
        reports_velocity=t.boolean("reports_velocity", d["reports_velocity"]),
        velocity_sigma_mps=t.number("velocity_sigma_mps", d["velocity_sigma_mps"], lo=0.0),
        # AIS without a rate_hz reports on the Class A schedule; a rate_hz given is fixed.
        schedule=t.string("schedule", "ais-class-a" if kind == "ais" and "rate_hz" not in
                          t.data else "fixed", choices=TARGET_SCHEDULES),
        tracker=t.string("tracker", "singer", choices=TRACKERS),
        weave=t.boolean("weave", False),
        target_timeout_s=t.number("target_timeout_s", None, lo=0.5, hi=600.0),
    )
    t.done()
    return spec


def _gnss(t: _Table) -> GnssSpec:
    d = GnssSpec()
    spec = GnssSpec(
        rate_hz=t.number("rate_hz", d.rate_hz, lo=0.0, lo_open=True, hi=100.0),
        position_sigma_m=t.number("position_sigma_m", d.position_sigma_m, lo=0.0),
        heading_sigma_rad=math.radians(
            t.number("heading_sigma_deg", math.degrees(d.heading_sigma_rad), lo=0.0, hi=45.0)),
        velocity_sigma_mps=t.number("velocity_sigma_mps", d.velocity_sigma_mps, lo=0.0),
        yaw_rate_sigma_rad_s=math.radians(t.number(
            "yaw_rate_sigma_deg_s", math.degrees(d.yaw_rate_sigma_rad_s), lo=0.0, hi=45.0)),
    )
    t.done()
    return spec


def _sensors(t: _Table) -> tuple[TargetSourceSpec, GnssSpec]:
    source = _target_source(t.table("target"))
    gnss = _gnss(t.table("gnss"))
    t.done()
    return source, gnss


def _fault(t: _Table, duration_s: float) -> FaultSpec:
    time_s = t.number("time_s", lo=0.0)
    if time_s > duration_s:
        raise t.fail("time_s", f"must be within the run (<= duration_s {duration_s:g})")
    kind = t.string("kind", choices=FAULT_KINDS)
    dur = t.number("duration_s", lo=0.0, lo_open=True)
    pt = t.table("params")
    params: list[tuple[str, float | str | bool]] = []
    for key, value in pt.data.items():
        if isinstance(value, bool | str):
            params.append((key, value))
        else:
            params.append((key, pt.number(key)))
        pt.used.add(key)
    pt.done()
    t.done()
    return FaultSpec(time_s=time_s, kind=kind, duration_s=dur, params=tuple(params))


_GUIDANCE_RANGES: dict[str, dict[str, Any]] = {
    "astern_gain": {"lo": 0.0},
    "astern_bias_max_rad": {"lo": 0.0, "hi": math.pi},
    "range_time_constant_s": {"lo": 0.0, "lo_open": True},  # guidance divides by it
    "closing_speed_max_mps": {"lo": 0.0},
    "speed_min_mps": {"lo": 0.0},
    "speed_max_mps": {"lo": 0.0},
    "turn_speed_mps": {"lo": 0.0},
}
"""The range of each GuidanceParams field a scenario may set (a field not listed: finite)."""


def _guidance(t: _Table) -> GuidanceParams:
    kwargs: dict[str, float] = {}
    names = {f.name for f in dataclasses.fields(GuidanceParams)}
    for key in t.data:
        if key not in names:
            raise t.fail(key, "unknown key (not a GuidanceParams field)")
        kwargs[key] = t.number(key, **_GUIDANCE_RANGES.get(key, {}))
    t.done()
    params = GuidanceParams(**kwargs)
    if params.speed_min_mps > params.speed_max_mps:
        raise t.fail("speed_min_mps", f"must be <= speed_max_mps ({params.speed_max_mps:g}), "
                                      f"got {params.speed_min_mps:g}")
    return params


def _controllers(t: _Table) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    """Each [controller.<name>] table: a known controller, and only settings it has (a typo
    would otherwise leave the run on the default without a word)."""
    out = []
    for name in t.data:
        if name not in CONTROLLER_NAMES:
            raise t.fail(name, f"unknown controller (known: {', '.join(CONTROLLER_NAMES)})")
        sub = t.table(name)
        kinds = setting_kinds(name)
        items = []
        for key in sub.data:
            if key not in kinds:
                raise sub.fail(key, f"controller {name!r} has no such setting"
                                    f"{_did_you_mean(key, kinds)}")
            items.append((key, _setting(sub, key, kinds[key])))  # marks it read
        sub.done()
        out.append((name, tuple(items)))
    t.done()
    return tuple(out)


def _setting(t: _Table, key: str, kind: str) -> Any:
    """A controller setting read by the table's own readers for the kind its field takes:
    true/false for a flag, a finite number for a float, an integral one for an int. A text
    setting (the QP solver's name, ...) is not set from a scenario: the daemon's
    parameters, which `autopilot sim` maps the table to, are numbers."""
    if kind == "bool":
        return t.boolean(key)
    if kind == "str":
        raise t.fail(key, "a text setting; not set from a scenario file")
    value = t.data[key]
    if kind == "int" and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise t.fail(key, f"expected an integer, got {value!r}")
    number = t.number(key)
    if kind == "int" and not number.is_integer():
        raise t.fail(key, f"expected an integer, got {value!r}")
    return number


def _plots(t: _Table, duration_s: float) -> tuple[float, ...]:
    snaps = t.numbers("snapshot_times_s", (), lo=0.0)
    if any(s > duration_s for s in snaps):
        raise t.fail("snapshot_times_s", f"every time must be <= duration_s ({duration_s:g})")
    t.done()
    return tuple(snaps)


def parse_scenario(data: Mapping[str, Any], src: str, name: str | None = None) -> Scenario:
    """Validate a scenario's TOML tables into a :class:`Scenario`."""
    top = _Table(src, "", data)
    duration = top.number("duration_s", lo=0.0, lo_open=True, hi=86_400.0)
    dt = top.number("dt_s", 0.1, lo=0.0, lo_open=True, hi=1.0)
    period = top.number("control_period_s", 1.0, lo=0.0, lo_open=True, hi=10.0)
    ratio = period / dt
    if abs(ratio - round(ratio)) > 1e-9:
        raise top.fail("dt_s", f"control_period_s ({period:g}) must be a multiple of dt_s")
    source, gnss = _sensors(top.table("sensors"))
    scenario = Scenario(
        name=top.string("name", name or Path(src).stem),
        source=src,
        description=top.string("description", ""),
        duration_s=duration,
        dt_s=dt,
        control_period_s=period,
        seed=top.integer("seed", 0, lo=0),
        vessel=_vessel(top.table("vessel", required=True)),
        environment=_environment(top.table("environment")),
        start=_start(top.table("start", required=True)),
        target=_target(top.table("target", required=True)),
        zone=_zone(top.table("zone", required=True)),
        target_source=source,
        gnss=gnss,
        guidance=_guidance(top.table("guidance")),
        faults=tuple(_fault(ft, duration) for ft in top.array_of_tables("faults")),
        snapshot_times_s=_plots(top.table("plots"), duration),
        controller_overrides=_controllers(top.table("controller")),
    )
    top.done()
    return scenario


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in sitl/scenarios."""
    folder = resources.files("sitl") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_suites() -> list[str]:
    """Names of the suites shipped in sitl/suites (each a folder of scenario files)."""
    folder = resources.files("sitl") / "suites"
    return sorted(p.name for p in folder.iterdir() if p.is_dir() and not p.name.startswith("_"))


def suite_scenarios(suite: str) -> list[str]:
    """The scenarios of a suite, sorted: ``SUITE/NAME`` for a built-in suite, else the paths
    of the ``*.toml`` files in the folder ``suite``."""
    folder = Path(suite)
    if folder.is_dir():
        files = sorted(str(p) for p in folder.glob("*.toml"))
        if not files:
            raise ScenarioError(f"suite {suite}: no *.toml scenario files in the folder")
        return files
    resource = resources.files("sitl") / "suites" / suite
    if "/" in suite or not resource.is_dir():
        known = ", ".join(builtin_suites())
        raise ScenarioError(f"suite {suite!r}: no such built-in suite or folder (known: {known})")
    return sorted(f"{suite}/{p.name[:-5]}" for p in resource.iterdir() if p.name.endswith(".toml"))


def suite_member(text_name: str) -> Any:
    """The resource of ``SUITE/NAME`` when it names a scenario of a built-in suite, else None."""
    suite, sep, name = text_name.partition("/")
    if not sep or "/" in name or not suite or not name or name.endswith(".toml"):
        return None
    resource = resources.files("sitl") / "suites" / suite / f"{name}.toml"
    return resource if resource.is_file() else None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name (``NAME`` or ``SUITE/NAME``), or a file by path."""
    text_name = str(name_or_path)
    path = Path(text_name)
    member = None if path.exists() else suite_member(text_name)
    is_path = member is None and (path.suffix == ".toml" or path.exists() or "/" in text_name)
    if member is not None:
        src = f"{text_name}.toml"
        raw = member.read_bytes()
    elif is_path:
        src = text_name
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise ScenarioError(f"scenario {src}: cannot read file ({exc.strerror})") from None
    else:
        resource = resources.files("sitl") / "scenarios" / f"{text_name}.toml"
        src = f"{text_name}.toml"
        if not resource.is_file():
            known = ", ".join(builtin_scenarios())
            raise ScenarioError(f"scenario {text_name!r}: no such built-in (known: {known})")
        raw = resource.read_bytes()
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except ValueError as exc:  # TOMLDecodeError, not UTF-8, an integer of over 4300 digits
        first = str(exc).splitlines()[0]
        raise ScenarioError(f"scenario {src}: not valid TOML: {first}") from None
    return parse_scenario(data, src, path.stem if is_path or member is not None else text_name)


def with_overrides(
    scenario: Scenario, *, seed: int | None = None, duration_s: float | None = None
) -> Scenario:
    """A copy with the seed and/or duration replaced (the CLI's --seed / --duration)."""
    changes: dict[str, Any] = {}
    if seed is not None:
        if seed < 0:
            raise ScenarioError(f"scenario {scenario.source}: seed: must be >= 0, got {seed}")
        changes["seed"] = seed
    if duration_s is not None:
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ScenarioError(
                f"scenario {scenario.source}: duration_s: must be > 0, got {duration_s:g}")
        changes["duration_s"] = duration_s
        changes["snapshot_times_s"] = tuple(s for s in scenario.snapshot_times_s
                                            if s <= duration_s)
        changes["faults"] = tuple(f for f in scenario.faults if f.time_s <= duration_s)
    return dataclasses.replace(scenario, **changes)
