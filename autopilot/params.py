"""Every run-time tunable, declared once, and the store that validates, persists and serves them.

The table `PARAMS` is the only place a tunable is declared (as ArduPilot's AP_GROUPINFO): name
(at most 16 characters, the MAVLink param_id limit), type, unit, range, default, description,
the fields it drives and the config.toml key that seeds it. The consumers take their fields
from it (`consumer_fields`), config.py takes those keys' defaults and ranges from it, and a
test sets every parameter at run time and checks that its consumers see it. The same table is served
over MAVLink (autopilot/gcs/params.py), shown by `autopilot params` (`format_table`), and
persisted as JSON next to the config. The set of names and their order never change while the
daemon runs, so a parameter's index is stable once a ground station has read the list.
"""

from __future__ import annotations

import contextlib
import enum
import functools
import hashlib
import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_type_hints

import structlog

from mpc.bompc import BompcParams
from mpc.guidance import GuidanceParams

log = structlog.get_logger(__name__)

ParamKind = Literal["float", "int"]
ParamValue = float | int
Listener = Callable[[str, ParamValue], None]

MAX_NAME_LEN = 16


class ParamError(ValueError):
    """A parameter declaration or default override that cannot be used; names the parameter."""


CONSUMERS: dict[str, str] = {
    "bompc": "mpc.bompc.BompcParams field (the BOMPC controller)",
    "zone": "mpc.guidance.Zone field (either controller's tracking zone)",
    "guidance": "mpc.guidance.GuidanceParams field (either controller's guidance)",
    "failsafe": "autopilot.failsafes.Settings field",
    "navigation": "autopilot.navigation.Navigator attribute",
    "tracker": "autopilot.targets.TargetTracker attribute",
    "link": "read by the ground-station link at every use (autopilot/gcs/link.py)",
    "stream": "rate of the telemetry stream that names the parameter (autopilot/gcs/streams.py)",
}
"""Who a parameter drives: the part before the dot of each entry of `ParamSpec.drives`."""


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One tunable: its name, type, unit, range, default, meaning and what it drives."""

    name: str
    kind: ParamKind
    unit: str
    min: float
    max: float
    default: float
    description: str
    drives: tuple[str, ...] = ()
    """The fields the value sets, each "consumer.field" (consumers: `CONSUMERS`)."""
    config_key: str = ""
    """The config.toml key that gives the default ("" if only [params] does)."""
    labels: tuple[str, ...] = ()
    """A choice: the config word for each integer value (value i is labels[i])."""

    def check(self, value: object) -> tuple[ParamValue | None, str]:
        """Return the value converted to this parameter's type, or None and why not."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return None, f"{self.name}: must be a number (got {value!r})"
        if isinstance(value, int) and not _fits_float(value):
            # math.isfinite() and float() raise OverflowError beyond float range.
            return None, (f"{self.name}: {value.bit_length()}-bit integer outside "
                          f"[{self.min:g}, {self.max:g}] {self.unit}")
        if not math.isfinite(value):
            return None, f"{self.name}: must be finite (got {value})"
        if self.kind == "int":
            if float(value) != math.floor(value):
                return None, f"{self.name}: must be an integer (got {value})"
            value = int(value)
        else:
            value = float(value)
        if not self.min <= value <= self.max:
            return None, (f"{self.name}: {value:g} outside [{self.min:g}, {self.max:g}] "
                          f"{self.unit}").rstrip()
        return value, ""

    def fields(self, consumer: str) -> list[str]:
        """The fields of `consumer` this parameter drives."""
        return [d.partition(".")[2] for d in self.drives if d.partition(".")[0] == consumer]


def _fits_float(value: int) -> bool:
    """True if the integer converts to a float (JSON and TOML integers may be far larger)."""
    try:
        float(value)
    except OverflowError:
        return False
    return True


def _f(name: str, unit: str, lo: float, hi: float, default: float, description: str,
       *drives: str, config: str = "") -> ParamSpec:
    return ParamSpec(name, "float", unit, lo, hi, default, description, drives, config)


def _i(name: str, unit: str, lo: int, hi: int, default: int, description: str,
       *drives: str, config: str = "", labels: tuple[str, ...] = ()) -> ParamSpec:
    return ParamSpec(name, "int", unit, lo, hi, default, description, drives, config, labels)


def _sr(suffix: str, message: str, default_hz: float) -> ParamSpec:
    return _f("SR_" + suffix, "Hz", 0.0, 50.0, default_hz,
              f"rate of {message} to each ground station (0 = off)", "stream.rate_hz")


_MPC = BompcParams()
_GUI = GuidanceParams()

PARAMS: tuple[ParamSpec, ...] = (
    # BOMPC (Eq. 8, 10, 15, 17); defaults are mpc.bompc.BompcParams' (docs/decisions.md).
    # Weights act on normalised errors (D9): speed / service speed, n / n_max, δ / δ_max.
    _f("MPC_Q1", "", 0.0, 1e6, _MPC.q1, "weight on the surge-speed error (Eq. 10)", "bompc.q1"),
    _f("MPC_R1", "", 0.0, 1e6, _MPC.r1, "weight on the propeller speed (Eq. 10)", "bompc.r1"),
    _f("MPC_Q2", "", 0.0, 1e6, _MPC.q2, "weight on the heading error (Eq. 17)", "bompc.q2"),
    _f("MPC_R2", "", 0.0, 1e6, _MPC.r2, "weight on the rudder angle (Eq. 17)", "bompc.r2"),
    _f("MPC_R1_MOVE", "", 0.0, 1e6, _MPC.r1_move, "weight on propeller changes (D14)",
       "bompc.r1_move"),
    _f("MPC_R2_MOVE", "", 0.0, 1e6, _MPC.r2_move, "weight on rudder changes (D14)",
       "bompc.r2_move"),
    _f("MPC_R1_TRAV", "", 0.0, 1e6, _MPC.r1_travel, "weight on propeller travel |dn| (D22)",
       "bompc.r1_travel"),
    _f("MPC_R2_TRAV", "", 0.0, 1e6, _MPC.r2_travel, "weight on rudder travel |d delta| (D22)",
       "bompc.r2_travel"),
    _f("MPC_REG_TRAV", "", 0.0, 1e6, _MPC.regime_travel_weight,
       "ahead/astern choice: weight on a plan's propeller travel (D20)",
       "bompc.regime_travel_weight"),
    _f("MPC_QTERM", "", 0.0, 1e6, _MPC.q_terminal, "weight on the steady-speed error (D13)",
       "bompc.q_terminal"),
    _f("MPC_BIAS_K", "", 0.0, 1.0, _MPC.bias_gain, "surge-disturbance observer gain (D12)",
       "bompc.bias_gain"),
    _f("MPC_CUR_K", "", 0.0, 1.0, _MPC.current_gain,
       "current (set and drift) observer gain, 0 = off (D25)", "bompc.current_gain"),
    _f("MPC_YAW_K", "", 0.0, 1.0, _MPC.yaw_bias_gain,
       "yaw-moment observer gain, 0 = off (D25)", "bompc.yaw_bias_gain"),
    _i("MPC_FLOOR_WTR", "", 0, 1, int(_MPC.water_speed_floor),
       "1: zero-thrust floor at the speed through the water (D33)", "bompc.water_speed_floor"),
    _i("MPC_IDLE", "", 0, 1, int(_MPC.idle),
       "1: idle the propeller at 0 where it would rest on the zero-thrust floor (D38)",
       "bompc.idle"),
    _i("MPC_TGT_CHORD", "", 0, 1, int(_MPC.course_from_forecast),
       "1: the target's course along the horizon from the tracker's forecast (D35)",
       "bompc.course_from_forecast"),
    _i("MPC_REG_DWELL", "steps", 0, 600, _MPC.regime_dwell_steps,
       "least steps between two ahead/astern switches (D20)", "bompc.regime_dwell_steps"),
    _i("MPC_NP", "steps", 1, 100, _MPC.n_p, "prediction horizon N_P", "bompc.n_p",
       config="control.horizon_steps"),
    _i("MPC_NC", "steps", 1, 100, _MPC.n_c, "control horizon N_C (at most N_P)", "bompc.n_c",
       config="control.control_steps"),
    _i("MPC_TAIL_MOVES", "", 1, 50, _MPC.tail_moves,
       "long horizon: blocked moves over the tail (at most MPC_TAIL_N) (D34)",
       "bompc.tail_moves"),
    _i("MPC_TAIL_N", "steps", 0, 50, _MPC.tail_steps,
       "long horizon: tail steps after N_P, 0 = off (D34)", "bompc.tail_steps"),
    _f("MPC_TAIL_STEP", "L/U", 0.05, 20.0, _MPC.tail_step_hull_times,
       "long horizon: one tail step in hull times L_pp/U_service (D34)",
       "bompc.tail_step_hull_times"),
    _f("MPC_TAIL_W", "", 0.0, 1e6, _MPC.tail_weight,
       "long horizon: weight on the tail's range (or speed) error per T_c (D34)",
       "bompc.tail_weight"),
    _f("MPC_TAIL_HW", "", 0.0, 1e6, _MPC.tail_heading_weight,
       "long horizon: weight on the tail's heading error per T_c (D34)",
       "bompc.tail_heading_weight"),
    _f("MPC_HU", "", 0.0, 2.0, _MPC.h_u, "surge-prediction feedback gain h_u (Eq. 8)",
       "bompc.h_u"),
    _f("MPC_HPSI", "", 0.0, 2.0, _MPC.h_psi, "heading-prediction feedback gain h_psi (Eq. 15)",
       "bompc.h_psi"),
    # Tracking zone (Eq. 3, corrected: d_b = (d1 + d2)/2 + d_T·|β_T|, clamped to [d2, d1]).
    _f("TRK_D1", "m", 1.0, 20000.0, 500.0, "outer radius d1 of the tracking zone", "zone.d1_m",
       config="control.d1_m"),
    _f("TRK_D2", "m", 0.5, 20000.0, 300.0, "inner radius d2 of the tracking zone (< d1)",
       "zone.d2_m", config="control.d2_m"),
    _f("TRK_DT", "m/rad", 0.0, 10000.0, 0.0, "optimal-distance growth d_T per rad of beta_T",
       "zone.d_t_m_per_rad", config="control.d_t_m_per_rad"),
    # Guidance; defaults are mpc.guidance.GuidanceParams'.
    _f("GUI_TAU_S", "s", 1.0, 600.0, _GUI.range_time_constant_s,
       "time constant of the commanded range-error decay", "guidance.range_time_constant_s"),
    _f("GUI_VCLOSE", "m/s", 0.0, 20.0, _GUI.closing_speed_max_mps,
       "largest closing speed relative to the target's speed", "guidance.closing_speed_max_mps"),
    _f("GUI_VTURN", "m/s", 0.0, 20.0, _GUI.turn_speed_mps,
       "least desired speed with the target abaft the beam", "guidance.turn_speed_mps"),
    _f("GUI_ASTERN_K", "", 0.0, 5.0, _GUI.astern_gain,
       "heading bias towards the target's stern axis per rad of beta_T (0 = pure LOS)",
       "guidance.astern_gain"),
    _f("SPD_MAX", "m/s", 0.0, 30.0, _GUI.speed_max_mps,
       "largest speed through the water the guidance asks for (DO_CHANGE_SPEED may lower it)",
       "guidance.speed_max_mps", config="control.speed_max_mps"),
    # Follow target (ArduPilot FOLL_SYSID semantics).
    _i("FOLL_SYSID", "", 0, 255, 0,
       "MAVLink system id of the target (0 = first seen, forgotten after 10 s silence)",
       "link.follow_sysid", "tracker.follow_sysid", config="target.follow_sysid"),
    # Failsafes: condition -> timeout -> action.
    _f("FS_GNSS_TMO", "s", 0.1, 60.0, 1.5, "own-ship position older than this raises GNSS",
       "failsafe.gnss_timeout_s", "navigation.timeout_s", config="failsafe.gnss_timeout_s"),
    _f("FS_HDG_TMO", "s", 0.1, 60.0, 1.5, "own-ship heading older than this raises heading",
       "failsafe.heading_timeout_s", "navigation.heading_timeout_s",
       config="failsafe.heading_timeout_s"),
    _f("FS_TGT_TMO", "s", 0.5, 600.0, 10.0, "target track older than this raises target",
       "failsafe.target_timeout_s", "tracker.lose_after_s", config="failsafe.target_timeout_s"),
    _f("FS_ACT_TMO", "s", 0.1, 60.0, 1.0, "actuator feedback older than this raises actuator",
       "failsafe.actuator_timeout_s", config="failsafe.actuator_timeout_s"),
    _i("FS_ACT_ACT", "", 0, 1, 1, "Actuator failsafe action: 0 HOLD, 1 HOLD and disarm",
       "failsafe.actuator_disarm", config="failsafe.actuator_action",
       labels=("hold", "hold_disarm")),
    _f("FS_GCS_TMO", "s", 1.0, 600.0, 10.0, "no ground-station heartbeat for this raises GCS",
       "failsafe.gcs_timeout_s", "link.gcs_timeout_s", config="failsafe.gcs_timeout_s"),
    _i("FS_GCS_ACT", "", 0, 1, 1, "GCS failsafe action: 0 none, 1 HOLD", "failsafe.gcs_action",
       config="failsafe.gcs_action", labels=("none", "hold")),
    _i("FS_RESUME", "", 0, 1, 0, "1: resume FOLLOW once the failsafe that stopped it clears",
       "failsafe.resume_follow", config="failsafe.resume_follow"),
    # Telemetry stream rates (autopilot/gcs/streams.py); SET_MESSAGE_INTERVAL overrides per link.
    _sr("SYS_STATUS", "SYS_STATUS", 1.0),
    _sr("GPS_RAW", "GPS_RAW_INT (bow receiver)", 1.0),
    _sr("GPS2_RAW", "GPS2_RAW (stern receiver)", 1.0),
    _sr("GLOBAL_POS", "GLOBAL_POSITION_INT", 4.0),
    _sr("ATTITUDE", "ATTITUDE", 4.0),
    _sr("VFR_HUD", "VFR_HUD", 2.0),
    _sr("SERVO_OUT", "SERVO_OUTPUT_RAW", 1.0),
    _sr("NAV_CTRL", "NAV_CONTROLLER_OUTPUT", 1.0),
    _sr("NAMED_VAL", "the NAMED_VALUE_FLOAT set", 1.0),
    _sr("ADSB", "ADSB_VEHICLE (the target)", 1.0),
    _sr("AIS", "AIS_VESSEL (the target)", 0.0),
    _sr("CURR_MODE", "CURRENT_MODE", 1.0),
)

SPECS: dict[str, ParamSpec] = {s.name: s for s in PARAMS}
"""The table by name."""
_DRIVEN: dict[str, list[tuple[str, str]]] = {
    c: [(s.name, f) for s in PARAMS for f in s.fields(c)] for c in CONSUMERS}
"""(parameter, field) pairs of each consumer, in table order."""


def consumer_fields(consumer: str, values: Mapping[str, ParamValue],
                    cls: type | None = None) -> dict[str, Any]:
    """{field: value} for every field of `consumer` a parameter drives, from `values`.

    With `cls` (the consumer's dataclass) each value takes the field's declared type: a bool
    from 0/1, an enum member by its position (FS_GCS_ACT 0 is the first member), int or float.
    """
    hints = _hints(cls) if cls is not None else {}
    return {name: _as(hints.get(name), values[param]) for param, name in _DRIVEN[consumer]}


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The field types of a consumer's dataclass (resolved once per class)."""
    return get_type_hints(cls)


def _as(typ: Any, value: ParamValue) -> Any:
    """A parameter's number as a field of type `typ` (None: the number itself)."""
    if typ is bool:
        return bool(value)
    if isinstance(typ, type) and issubclass(typ, enum.Enum):
        return list(typ)[int(value)]
    if typ is int:
        return int(value)
    if typ is float:
        return float(value)
    return value


Constraint = tuple[str, Callable[[Mapping[str, ParamValue]], bool], tuple[str, ...]]
CONSTRAINTS: tuple[Constraint, ...] = (
    ("TRK_D2 must be less than TRK_D1", lambda v: v["TRK_D2"] < v["TRK_D1"],
     ("TRK_D1", "TRK_D2")),
    ("MPC_NC must not exceed MPC_NP", lambda v: v["MPC_NC"] <= v["MPC_NP"],
     ("MPC_NP", "MPC_NC")),
    ("MPC_TAIL_MOVES must not exceed MPC_TAIL_N",
     lambda v: v["MPC_TAIL_N"] == 0 or v["MPC_TAIL_MOVES"] <= v["MPC_TAIL_N"],
     ("MPC_TAIL_N", "MPC_TAIL_MOVES")),
)
"""Rules across parameters: (message, holds(values), the parameters involved)."""


def _broken(values: Mapping[str, ParamValue]) -> list[Constraint]:
    """The cross-parameter rules the values break."""
    return [c for c in CONSTRAINTS if not c[1](values)]


class ParamStore:
    """The current value of every parameter: get/set by name or index, validated and persisted.

    Defaults come from `specs`, then `defaults` (the daemon's config.toml values), then the
    persisted file at `path` if it exists. Listeners are called after every accepted change.

    The file carries a SHA-256 of its values, and each save first keeps the previous good
    generation in `<path>.bak`. A file that fails its check (torn, edited, bit-flipped, not
    JSON) is moved aside to `<path>.corrupt-<UTC stamp>`, never overwritten; the previous
    generation is used if it checks, else the defaults, and `integrity_problem` says so until
    an operator sets a parameter (which writes a fresh checked file). The daemon refuses to
    arm while it is set (a pre-arm reason and a STATUSTEXT). With `move_aside=False` (a
    read-only listing) the file is only read.
    """

    def __init__(
        self,
        specs: tuple[ParamSpec, ...] = PARAMS,
        defaults: Mapping[str, float] | None = None,
        path: Path | None = None,
        move_aside: bool = True,
    ) -> None:
        self._specs = specs
        self._index = {s.name: i for i, s in enumerate(specs)}
        self._check_specs()
        self._defaults: dict[str, ParamValue] = {}
        for spec in specs:
            value, reason = spec.check(spec.default)
            if value is None:
                raise ParamError(f"bad table default: {reason}")
            self._defaults[spec.name] = value
        for name, raw in (defaults or {}).items():
            spec = self.spec(name)
            value, reason = spec.check(raw)
            if value is None:
                raise ParamError(f"default override {reason}")
            self._defaults[name] = value
        for message, _holds, _names in _broken(self._defaults):
            raise ParamError(f"default overrides: {message}")
        self._values: dict[str, ParamValue] = dict(self._defaults)
        self._listeners: list[Listener] = []
        self.path = path
        self.load_problems: list[str] = []
        self.integrity_problem = ""
        """Why the persisted values cannot be trusted (empty when they can): blocks arming."""
        self._move_aside = move_aside
        self._good_text: bytes | None = None
        """The last file content that passed its check (becomes the backup at the next save)."""
        if path is not None:
            self.load_problems = self._load_checked(path)

    def _check_specs(self) -> None:
        """Reject a malformed table at construction, naming the parameter."""
        if len(self._index) != len(self._specs):
            raise ParamError("duplicate parameter names in the table")
        for s in self._specs:
            if not s.name or len(s.name) > MAX_NAME_LEN or not s.name.isascii():
                raise ParamError(f"{s.name!r}: name must be 1..{MAX_NAME_LEN} ASCII characters")
            if not s.min <= s.max:
                raise ParamError(f"{s.name}: min above max")

    # --- reading -------------------------------------------------------------------------

    def __len__(self) -> int:
        """Number of parameters."""
        return len(self._specs)

    def __iter__(self) -> Iterator[ParamSpec]:
        """The specs in their stable index order."""
        return iter(self._specs)

    def __contains__(self, name: object) -> bool:
        """True if `name` is a parameter."""
        return name in self._index

    def spec(self, name: str) -> ParamSpec:
        """The declaration of `name`; KeyError naming it if unknown."""
        try:
            return self._specs[self._index[name]]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}") from None

    def spec_at(self, index: int) -> ParamSpec:
        """The declaration at `index`; IndexError if out of range."""
        if not 0 <= index < len(self._specs):
            raise IndexError(f"parameter index {index} outside 0..{len(self._specs) - 1}")
        return self._specs[index]

    def index(self, name: str) -> int:
        """The stable index of `name`."""
        self.spec(name)
        return self._index[name]

    def get(self, name: str) -> ParamValue:
        """The current value of `name`."""
        self.spec(name)
        return self._values[name]

    def default(self, name: str) -> ParamValue:
        """The default of `name` after the constructor's overrides."""
        self.spec(name)
        return self._defaults[name]

    def snapshot(self) -> dict[str, ParamValue]:
        """A copy of every current value, in index order."""
        return dict(self._values)

    # --- changing ------------------------------------------------------------------------

    def validate(self, name: str, value: object) -> tuple[ParamValue | None, str]:
        """The converted value if `name` may be set to `value` now, else None and the reason."""
        if name not in self._index:
            return None, f"unknown parameter {name!r}"
        converted, reason = self.spec(name).check(value)
        if converted is None:
            return None, reason
        candidate = dict(self._values)
        candidate[name] = converted
        broken = _broken(candidate)
        if broken:
            return None, broken[0][0]
        return converted, ""

    def set(self, name: str, value: object) -> tuple[bool, str]:
        """Set `name` if valid; persist, notify listeners; return (ok, reason if not)."""
        converted, reason = self.validate(name, value)
        if converted is None:
            return False, reason
        if self._values[name] == converted:
            return True, ""
        self._values[name] = converted
        if self.path is not None:
            try:
                self.save(self.path)
            except OSError as exc:
                log.error("params_save_failed", path=str(self.path), error=str(exc))
            else:
                if self.integrity_problem:
                    log.warning("params_integrity_confirmed", by=name,
                                was=self.integrity_problem)
                    self.integrity_problem = ""
        for listener in list(self._listeners):
            try:
                listener(name, converted)
            except Exception:
                log.exception("param_listener_failed", param=name)
        return True, ""

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Call `listener(name, value)` after each change; returns the unsubscribe function."""
        self._listeners.append(listener)

        def unsubscribe() -> None:
            if listener in self._listeners:
                self._listeners.remove(listener)

        return unsubscribe

    # --- persistence ---------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """Write the values that differ from the defaults to `path` atomically, checksummed.

        The previous good generation is written to `<path>.bak` first, so a crash at any
        point leaves at least one file that passes its check.
        """
        changed = {n: v for n, v in self._values.items() if v != self._defaults[n]}
        data = (json.dumps({"params": changed, "sha256": _digest(changed)}, indent=1,
                           sort_keys=True) + "\n").encode()
        path = Path(path)
        if self._good_text is not None and self._good_text != data:
            atomic_write(backup_path(path), self._good_text)
        atomic_write(path, data)
        self._good_text = data

    def _load_checked(self, path: Path) -> list[str]:
        """Load `path`, or its backup if `path` fails its check; record why it failed."""
        path = Path(path)
        entries, why, data = _read_checked(path)
        if entries is not None:
            self._good_text = data
            return self._load(path, entries)
        if why == "missing":
            bak = backup_path(path)
            entries, _bak_why, data = _read_checked(bak)
            if entries is None:
                return []  # first run: no file, no backup
            self._set_integrity(f"params file {path.name} missing; previous generation used")
            self._good_text = data
            return [f"{path}: {self.integrity_problem}", *self._load(bak, entries)]
        moved = self._quarantine(path)
        bak = backup_path(path)
        entries, _bak_why, data = _read_checked(bak)
        where = f"moved to {moved.name}" if moved is not None else "left in place"
        if entries is not None:
            self._set_integrity(f"params file {path.name} {why}, {where}; "
                                "previous generation used")
            self._good_text = data
            return [f"{path}: {self.integrity_problem}", *self._load(bak, entries)]
        self._set_integrity(f"params file {path.name} {why}, {where}; defaults used")
        return [f"{path}: {self.integrity_problem}"]

    def _set_integrity(self, problem: str) -> None:
        self.integrity_problem = problem
        log.error("params_file_corrupt", problem=problem)

    def _quarantine(self, path: Path) -> Path | None:
        """Move a file that failed its check aside (never overwrite it); None if not moved."""
        if not self._move_aside:
            return None
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        target = path.with_name(f"{path.name}.corrupt-{stamp}")
        n = 1
        while target.exists():
            n += 1
            target = path.with_name(f"{path.name}.corrupt-{stamp}-{n}")
        try:
            os.replace(path, target)
        except OSError as exc:
            log.error("params_file_move_failed", path=str(path), error=str(exc))
            return None
        return target

    def _load(self, path: Path, entries: dict[str, object]) -> list[str]:
        """Apply the persisted values; skip (and log) anything bad; return the problems."""
        problems: list[str] = []
        candidate = dict(self._values)
        for name, value in entries.items():
            if name not in self._index:
                problems.append(f"{path}: unknown parameter {name!r} skipped")
                continue
            converted, reason = self.spec(name).check(value)
            if converted is None:
                problems.append(f"{path}: {reason}; skipped")
                continue
            candidate[name] = converted
        for message, _holds, names in _broken(candidate):
            problems.append(f"{path}: {message}; {', '.join(names)} left at default")
            for n in names:
                candidate[n] = self._defaults[n]
        self._values = candidate
        for p in problems:
            log.warning("params_file_entry_skipped", problem=p)
        return problems

    # --- display -------------------------------------------------------------------------

    def format_table(self) -> str:
        """A text table of every parameter: name, value, default, unit, range, description."""
        rows = [("name", "value", "default", "unit", "range", "description")]
        for s in self._specs:
            rows.append((s.name, _fmt(self._values[s.name]), _fmt(self._defaults[s.name]),
                         s.unit, f"{_fmt(s.min)}..{_fmt(s.max)}", s.description))
        widths = [max(len(r[i]) for r in rows) for i in range(5)]
        lines = []
        for r in rows:
            cells = [r[i].ljust(widths[i]) for i in range(5)]
            lines.append("  ".join([*cells, r[5]]).rstrip())
        return "\n".join(lines)


def markdown_table(specs: tuple[ParamSpec, ...] = PARAMS) -> str:
    """The declaration as the Markdown table of docs/gcs.md (regenerate it with this)."""
    rows = ["| name | type | unit | range | default | description | drives | config.toml key |",
            "|---|---|---|---|---|---|---|---|"]
    for s in specs:
        drives = ", ".join(f"`{d}`" for d in s.drives)
        key = f"`{s.config_key}`" if s.config_key else ""
        desc = s.description.replace("|", "\\|")
        rows.append(f"| {s.name} | {s.kind} | {s.unit} | {_fmt(s.min)}..{_fmt(s.max)} | "
                    f"{_fmt(s.default)} | {desc} | {drives} | {key} |")
    return "\n".join(rows) + "\n"


def backup_path(path: Path) -> Path:
    """Where the previous good generation of a params file is kept."""
    path = Path(path)
    return path.with_name(path.name + ".bak")


def _digest(entries: Mapping[str, object]) -> str:
    """SHA-256 of the values in a canonical JSON form (what the file's "sha256" holds)."""
    canonical = json.dumps(entries, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def _read_checked(path: Path) -> tuple[dict[str, object] | None, str, bytes]:
    """(entries, "", raw bytes) for a file that passes its check, else (None, why, b"").

    A file without a "sha256" (written before files were checked) is taken entry by entry.
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, "missing", b""
    except OSError as exc:
        return None, f"unreadable ({exc.strerror})", b""
    try:
        raw = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:  # also a 5000-digit integer
        return None, f"not valid JSON ({_short(exc)})", b""
    entries = raw.get("params") if isinstance(raw, dict) else None
    if not isinstance(entries, dict):
        return None, "has no 'params' table", b""
    digest = raw.get("sha256")
    if digest is not None:
        try:
            expected = _digest(entries)
        except (TypeError, ValueError):
            expected = ""
        if digest != expected:
            return None, "fails its checksum", b""
    return entries, "", data


def _short(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 80 else text[:77] + "..."


def _fmt(value: float) -> str:
    """A compact number: integers without a point, floats to 6 significant digits."""
    if isinstance(value, int) or float(value).is_integer():
        return str(int(value))
    return f"{value:.6g}"


def atomic_write(path: Path, data: bytes) -> None:
    """Replace `path` with `data` atomically: temporary file in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # make the rename itself durable where supported
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)

