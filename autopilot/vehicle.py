"""The daemon's core, without I/O: inputs in, modes, arming, failsafes, the control step.

The async daemon (autopilot/daemon.py) feeds decoded messages in and pumps setpoints out;
everything that decides lives here, so a test walks every state × event without sockets.
The control step reads as its pipeline: sample → events → transition → control → publish.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from autopilot import gcs_vehicle as gv
from autopilot.config import Config
from autopilot.eventlog import get_logger
from autopilot.failsafes import Action, FailsafeMonitor, Health, Settings
from autopilot.modes import (
    STOP,
    Command,
    FollowMode,
    HoldMode,
    ManualMode,
    Mode,
    ModeInputs,
    ModeNumber,
)
from autopilot.navigation import Navigator
from autopilot.params import ParamStore
from autopilot.targets import TargetTracker
from autopilot.topics import Topic
from drivers.messages import (
    ActuatorFault,
    ActuatorFeedback,
    ActuatorSetpoint,
    FixQuality,
    TargetObservation,
)
from mpc.bompc import Bompc, BompcParams
from mpc.controllers import build_controller
from mpc.guidance import GuidanceParams, Zone
from mpc.tracker import track_timeout_s
from mpc.types import Controller, OwnShip, Setpoint, StepStatus, TargetTrack
from mpc.vessel import Vessel

Announce = Callable[[int, str], None]
"""(MAV_SEVERITY, text): what the daemon tells the ground stations and the log."""

SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6
MANUAL_TIMEOUT_S = 1.0
"""MANUAL_CONTROL older than this counts as no input: stop and centre."""
FEEDBACK_TOLERANCE_RPS = 0.25
FEEDBACK_TOLERANCE_RAD = math.radians(5.0)
FEEDBACK_DISAGREE_S = 3.0
"""The board's measured n/δ may lag the setpoint; disagreeing longer than this is a fault."""



@dataclass(frozen=True, slots=True)
class StepReport:
    """What one control step decided, for telemetry, logs and tests."""

    t_s: float
    mode: ModeNumber
    armed: bool
    command: Command
    own: OwnShip | None
    target: TargetTrack | None
    health: Health
    failsafes: tuple[str, ...]


class VehicleCore:
    """Modes, arming, failsafes and the control step (implements gcs_vehicle.Vehicle)."""

    def __init__(self, cfg: Config, vessel: Vessel, params: ParamStore,
                 announce: Announce | None = None,
                 origin: tuple[float, float, float] | None = None,
                 controller_overrides: dict[str, Any] | None = None) -> None:
        self.cfg = cfg
        self.vessel = vessel
        self.params = params
        self._announce_cb = announce
        self.log = get_logger("vehicle")
        fs = cfg.failsafe
        self.nav = Navigator(cfg.gnss, timeout_s=fs.gnss_timeout_s,
                             heading_timeout_s=fs.heading_timeout_s, origin=origin)
        self.tracker = TargetTracker(cfg.target)
        self.tracker.lose_after_s = self.target_timeout_s(fs.target_timeout_s)
        self.feedback: Topic[ActuatorFeedback] = Topic("actuator_feedback", 10.0)
        self.gcs_heartbeat: Topic[int] = Topic("gcs_heartbeat", 1.0)
        self.monitor = FailsafeMonitor()
        self.armed_ = False
        self.n_limit_rps = min(vessel.n_max_rps, cfg.actuators.n_max_rps)
        self.rudder_limit_rad = min(vessel.rudder_max_rad,
                                    math.radians(cfg.actuators.rudder_max_deg))
        self.n_rate_rps_s = min(vessel.n_rate_max_rps_s, cfg.actuators.n_rate_max_rps_s)
        self.rudder_rate_rad_s = min(vessel.rudder_rate_max_rad_s,
                                     math.radians(cfg.actuators.rudder_rate_max_deg_s))
        self.speed_limit_mps = cfg.control.speed_max_mps
        self._overrides = dict(controller_overrides or {})
        """BompcParams fields that are not parameters (a scenario's [controller.bompc])."""
        self.step_listeners: list[Callable[[StepReport], None]] = []
        self.controller: Controller = self._build_controller()
        self._modes: dict[ModeNumber, Mode] = {
            ModeNumber.MANUAL: ManualMode(self.n_limit_rps, self.rudder_limit_rad,
                                          vessel.reverse_allowed),
            ModeNumber.HOLD: HoldMode(),
            ModeNumber.FOLLOW: FollowMode(self.controller),
        }
        self.mode: Mode = self._modes[ModeNumber.HOLD]
        self._manual: tuple[float, float, float] | None = None  # (n frac, rudder frac, t)
        self._command = STOP
        self._last_setpoint: Setpoint | None = None
        self._sent_n = 0.0
        self._sent_d = 0.0
        self._sent_t: float | None = None
        self._disagree_since: float | None = None
        self._resume_pending = False
        self._seen: set[str] = set()
        self._params_dirty = True
        self.params.subscribe(self._on_param_change)
        self.last_report: StepReport | None = None
        self.announced = 0
        """Announcements made (each is one event in the log and one STATUSTEXT)."""
        self.now_s = 0.0

    # ---- wiring ----------------------------------------------------------------------
    def _announce(self, severity: int, text: str, **context: Any) -> None:
        self.announced += 1
        self.log.info("announce", text=text, severity=severity, **context)
        if self._announce_cb is not None:
            self._announce_cb(severity, text)

    def _on_param_change(self, name: str, value: object) -> None:
        self._params_dirty = True
        self.log.info("param_set", name=name, value=value)

    def _p(self, name: str) -> Any:
        return self.params.get(name)

    def _bompc_params(self) -> BompcParams:
        base = replace(BompcParams(), **self._overrides) if self._overrides else BompcParams()
        return replace(
            base,
            q1=float(self._p("MPC_Q1")), r1=float(self._p("MPC_R1")),
            q2=float(self._p("MPC_Q2")), r2=float(self._p("MPC_R2")),
            r1_move=float(self._p("MPC_R1_MOVE")), r2_move=float(self._p("MPC_R2_MOVE")),
            r1_travel=float(self._p("MPC_R1_TRAV")), r2_travel=float(self._p("MPC_R2_TRAV")),
            regime_travel_weight=float(self._p("MPC_REG_TRAV")),
            q_terminal=float(self._p("MPC_QTERM")), bias_gain=float(self._p("MPC_BIAS_K")),
            n_p=int(self._p("MPC_NP")), n_c=int(self._p("MPC_NC")),
            h_u=float(self._p("MPC_HU")), h_psi=float(self._p("MPC_HPSI")),
            t_c_s=self.cfg.control.period_s, solver=self.cfg.control.solver,
            n_max_rps=self.n_limit_rps, rudder_max_rad=self.rudder_limit_rad,
            n_rate_max_rps_s=self.n_rate_rps_s, rudder_rate_max_rad_s=self.rudder_rate_rad_s,
        )

    def _zone(self) -> Zone:
        return Zone(float(self._p("TRK_D1")), float(self._p("TRK_D2")), float(self._p("TRK_DT")))

    def _guidance(self) -> GuidanceParams:
        speed_max = min(float(self._p("SPD_MAX")), self.speed_limit_mps)
        return GuidanceParams(
            astern_gain=float(self._p("GUI_ASTERN_K")),
            range_time_constant_s=float(self._p("GUI_TAU_S")),
            closing_speed_max_mps=float(self._p("GUI_VCLOSE")),
            turn_speed_mps=float(self._p("GUI_VTURN")),
            speed_max_mps=speed_max,
        )

    def _build_controller(self) -> Controller:
        name = self.cfg.control.controller
        if name == "bompc":
            return Bompc(self.vessel, self._zone(), self._bompc_params(), self._guidance())
        return build_controller(name, self.vessel, self._zone(), self._guidance())

    def _apply_params(self) -> None:
        """Parameter changes take effect at the next controller step."""
        if not self._params_dirty:
            return
        self._params_dirty = False
        c: Any = self.controller
        c.zone = self._zone()
        c.guidance = self._guidance()
        if isinstance(c, Bompc):
            c.set_params(self._bompc_params())
        self.tracker.lose_after_s = self.target_timeout_s(float(self._p("FS_TGT_TMO")))

    def target_timeout_s(self, fs_tgt_tmo_s: float) -> float:
        """The Target failsafe's timeout: FS_TGT_TMO, but never under TRACK_TIMEOUT_PERIODS
        (3) of the source's report interval (a 0.2 Hz radar: 15 s, whatever FS_TGT_TMO says)."""
        return track_timeout_s(self.tracker.period_s, fs_tgt_tmo_s)

    def settings(self) -> Settings:
        """The failsafe settings from the FS_* parameters."""
        return Settings(
            gnss_timeout_s=float(self._p("FS_GNSS_TMO")),
            heading_timeout_s=float(self._p("FS_HDG_TMO")),
            target_timeout_s=self.target_timeout_s(float(self._p("FS_TGT_TMO"))),
            actuator_timeout_s=float(self._p("FS_ACT_TMO")),
            gcs_timeout_s=float(self._p("FS_GCS_TMO")),
            gcs_action=Action.HOLD if int(self._p("FS_GCS_ACT")) == 1 else Action.WARN,
            resume_follow=bool(int(self._p("FS_RESUME"))),
        )

    # ---- inputs (called by the daemon's I/O tasks) -------------------------------------------
    def on_gnss(self, msg: Any) -> None:
        """A decoded GNSS message from the bow or stern receiver."""
        self.nav.update(msg)

    def on_target_observation(self, obs: TargetObservation) -> None:
        """An AIS, radar or MAVLink observation of a contact."""
        own = self._own_now(obs.t)
        own_xy = (own.x_m, own.y_m) if own is not None else None
        self.tracker.update(obs, own_xy, self.nav.geodetic_to_ned)

    def on_actuator_feedback(self, fb: ActuatorFeedback) -> None:
        """A FEEDBACK frame from the STM32 board."""
        self.feedback.put(fb, fb.t)

    # ---- gcs_vehicle.Vehicle -------------------------------------------------------------------
    @property
    def system_id(self) -> int:
        """MAVLink system id."""
        return self.cfg.vehicle.system_id

    @property
    def armed(self) -> bool:
        """True while the actuators may move."""
        return self.armed_

    @property
    def custom_mode(self) -> int:
        """The current mode's number."""
        return int(self.mode.number)

    def modes(self) -> list[tuple[int, str]]:
        """Every selectable mode."""
        return [(int(n), n.name) for n in self._modes]

    def prearm_failures(self) -> list[str]:
        """Why arming would be refused now (empty when it would pass)."""
        now = self.now_s
        sol = self.nav.solution(now)
        reasons = []
        if not sol.fix_age_s <= float(self._p("FS_GNSS_TMO")):
            reasons.append("no GNSS fix")
        elif not sol.heading_age_s <= float(self._p("FS_HDG_TMO")):
            reasons.append("no heading")
        elif not sol.valid:
            reasons.append(f"navigation {sol.status}")
        fb = self.feedback
        if not fb.fresh(now, float(self._p("FS_ACT_TMO"))):
            reasons.append("no actuator link")
        elif fb.value is not None and fb.value.faults & _BLOCKING_FAULTS:
            reasons.append(f"actuator fault {ActuatorFault(fb.value.faults & _BLOCKING_FAULTS)!r}")
        return reasons

    def request_arm(self, arm: bool, force: bool) -> tuple[bool, str]:
        """Arm (after the pre-arm checks, unless forced) or disarm."""
        if not arm:
            if self.armed_:
                self.armed_ = False
                self._announce(SEV_NOTICE, "Disarmed")
            return True, ""
        if self.armed_:
            return True, ""
        reasons = [] if force else self.prearm_failures()
        if reasons:
            text = "PreArm: " + ", ".join(reasons)
            self._announce(SEV_CRITICAL, text, kind="arm_refused")
            return False, text
        self.armed_ = True
        self._announce(SEV_NOTICE, "Armed" + (" (forced)" if force else ""), kind="armed")
        return True, ""

    def request_mode(self, number: int, reason: str = "GCS command") -> tuple[bool, str]:
        """Switch mode if the new mode's entry checks pass."""
        try:
            target = self._modes[ModeNumber(number)]
        except (ValueError, KeyError):
            return False, f"unknown mode {number}"
        if target is self.mode:
            return True, ""
        sol = self.nav.solution(self.now_s)
        why = target.can_enter(sol.own is not None and sol.valid, self.tracker.valid(self.now_s))
        blocking = self.monitor.holding(target.number, self.settings())
        if not why and blocking:
            why = f"{', '.join(blocking)} failsafe active"
        if why:
            self._announce(SEV_WARNING, f"Mode change to {target.name} failed: {why}")
            return False, why
        self._set_mode(target, reason)
        return True, ""

    def _set_mode(self, target: Mode, reason: str) -> None:
        old = self.mode
        old.exit()
        self.mode = target
        target.enter(self._own_now(self.now_s))
        self._announce(SEV_INFO, f"Mode {target.name}", kind="mode_change", old=old.name,
                       reason=reason)

    def set_follow_sysid(self, sysid: int) -> tuple[bool, str]:
        """DO_FOLLOW: choose the system id to follow (0 stops following: HOLD)."""
        ok, why = self.params.set("FOLL_SYSID", sysid)
        if not ok:
            return False, why
        self.tracker.set_follow_id(str(sysid) if sysid else "0")
        if sysid == 0 and self.mode.number is ModeNumber.FOLLOW:
            self._set_mode(self._modes[ModeNumber.HOLD], "DO_FOLLOW 0")
        return True, ""

    def set_speed_limit(self, speed_mps: float) -> tuple[bool, str]:
        """DO_CHANGE_SPEED: cap the speed the guidance may ask for."""
        if not (math.isfinite(speed_mps) and speed_mps > 0.0):
            return False, f"speed {speed_mps} must be > 0"
        self.speed_limit_mps = speed_mps
        self._params_dirty = True
        self._announce(SEV_INFO, f"Speed limit {speed_mps:.2f} m/s")
        return True, ""

    def manual_control(self, x: float, y: float, z: float, r: float, source_sysid: int,
                       t_s: float) -> None:
        """MANUAL_CONTROL: x is throttle; y (right +) or r (counter-clockwise +) steers.

        MAVLink's r axis is positive counter-clockwise, a yaw to port, so it steers with
        its sign reversed; y is positive to the right (starboard), as the rudder here.
        """
        steer = -r if abs(r) >= abs(y) else y
        if all(math.isfinite(v) for v in (x, steer)):
            self._manual = (x, steer, t_s)

    def on_target_message(self, report: gv.TargetReport) -> None:
        """GLOBAL_POSITION_INT / FOLLOW_TARGET from the followed system."""
        from drivers.mavlink_target import observation_from_report

        obs = observation_from_report(report)
        if obs is not None:
            self.on_target_observation(obs)

    def on_gcs_heartbeat(self, sysid: int, t_s: float) -> None:
        """A ground station is there."""
        self.gcs_heartbeat.put(sysid, t_s)

    # ---- the control step --------------------------------------------------------------------
    def _own_now(self, t_s: float) -> OwnShip | None:
        sol = self.nav.solution(t_s)
        if sol.own is None:
            return None
        fb = self.feedback.value
        n, d = (fb.n_rps, fb.rudder_rad) if fb is not None and self.feedback.fresh(
            t_s, 1.0) else (self._sent_n, self._sent_d)
        return replace(sol.own, n_rps=n, delta_rad=d)

    def control_step(self, now_s: float) -> StepReport:
        """One T_c step: sample → events → transition → control → publish."""
        self.now_s = now_s
        self._apply_params()
        own, target, health = self._sample(now_s)
        events = self.monitor.update(health, self.settings())
        self._transition(events)
        command = self._control(now_s, own, target)
        return self._publish(now_s, command, own, target, health)

    def _sample(self, now_s: float) -> tuple[OwnShip | None, TargetTrack | None, Health]:
        """Read every input with its age."""
        sol = self.nav.solution(now_s)
        own = self._own_now(now_s) if sol.valid else None
        target = self.tracker.track(now_s)
        fb = self.feedback.value
        fault = False
        if fb is not None:
            fault = bool(fb.faults & _BLOCKING_FAULTS) or self._feedback_disagrees(fb, now_s)
        ctrl_failures = getattr(self.controller, "_mem", None)
        failures = ctrl_failures.failures if ctrl_failures is not None else 0
        for name, heard in (("gnss", math.isfinite(sol.fix_age_s)),
                            ("heading", math.isfinite(sol.heading_age_s)),
                            ("target", math.isfinite(self.tracker.age_s(now_s))),
                            ("actuator", self.feedback.count > 0)):
            if heard:
                self._seen.add(name)
        health = Health(
            now_s=now_s,
            fix_age_s=sol.fix_age_s,
            # Degraded: one antenna, or a fix below RTK fixed (docs/failsafes.md).
            fix_degraded=sol.degraded or (sol.status != "no-fix"
                                          and sol.quality < FixQuality.RTK_FIXED),
            heading_age_s=sol.heading_age_s,
            target_age_s=self.tracker.age_s(now_s),
            actuator_age_s=self.feedback.age_s(now_s),
            actuator_fault=fault,
            gcs_age_s=self.gcs_heartbeat.age_s(now_s),
            gcs_seen=self.gcs_heartbeat.count > 0,
            controller_failures=failures,
            inputs_seen=frozenset(self._seen),
        )
        return own, target, health

    def _feedback_disagrees(self, fb: ActuatorFeedback, now_s: float) -> bool:
        """Rudder stuck or propeller not responding: feedback far from setpoint for long."""
        if not self.armed_:
            self._disagree_since = None
            return False
        off = (abs(fb.n_rps - self._sent_n) > FEEDBACK_TOLERANCE_RPS + 0.1 * abs(self._sent_n)
               or abs(fb.rudder_rad - self._sent_d) > FEEDBACK_TOLERANCE_RAD)
        if not off:
            self._disagree_since = None
            return False
        if self._disagree_since is None:
            self._disagree_since = now_s
        return now_s - self._disagree_since > FEEDBACK_DISAGREE_S

    def _transition(self, events: list[Any]) -> None:
        """Announce failsafes; take HOLD where their action says; resume if configured."""
        settings = self.settings()
        for ev in events:
            sev = SEV_CRITICAL if ev.raised and ev.action is Action.HOLD else (
                SEV_WARNING if ev.raised else SEV_INFO)
            self._announce(sev, ev.message, kind="failsafe", name=ev.name, raised=ev.raised,
                           action=ev.action.value)
        holding = self.monitor.holding(self.mode.number, settings)
        if holding and self.mode.number is not ModeNumber.HOLD:
            if self.mode.number is ModeNumber.FOLLOW:
                self._resume_pending = True
            self._set_mode(self._modes[ModeNumber.HOLD], f"failsafe: {', '.join(holding)}")
        elif (self._resume_pending and self.mode.number is ModeNumber.HOLD
              and not self.monitor.holding(ModeNumber.FOLLOW, settings)
              and settings.resume_follow and self.armed_):
            self._resume_pending = False
            self.request_mode(ModeNumber.FOLLOW, reason="failsafe cleared: resume")
        if self.mode.number is not ModeNumber.HOLD:
            self._resume_pending = False

    def _control(self, now_s: float, own: OwnShip | None,
                 target: TargetTrack | None) -> Command:
        """The mode's command; disarmed means stop and centre whatever the mode."""
        manual = self._manual
        fresh = manual is not None and now_s - manual[2] <= MANUAL_TIMEOUT_S
        inputs = ModeInputs(now_s, own, target, manual[0] if fresh and manual else None,
                            manual[1] if fresh and manual else None)
        command = self.mode.update(inputs)
        if command.setpoint is not None:
            self._last_setpoint = command.setpoint
        elif (self.monitor.is_active("Controller") and own is not None
              and target is not None):
            # Shadow step: out of FOLLOW the controller's output is not used, but it is run
            # so that the Controller failsafe clears only once it solves again.
            self.controller.step(own, target)
        if not self.armed_:
            return STOP
        return command

    def _publish(self, now_s: float, command: Command, own: OwnShip | None,
                 target: TargetTrack | None, health: Health) -> StepReport:
        self._command = command
        report = StepReport(now_s, self.mode.number, self.armed_, command, own, target, health,
                            tuple(self.monitor.active))
        self.last_report = report
        sp = command.setpoint
        if sp is not None and sp.status is StepStatus.HELD:
            self.log.warning("controller_held", error=getattr(self.controller, "last_error", ""))
        for listener in self.step_listeners:
            listener(report)
        return report

    # ---- setpoints to the board (called at the setpoint rate) ------------------------------
    def setpoint(self, now_s: float) -> ActuatorSetpoint:
        """The setpoint for the board now: the command slewed within the rate limits.

        In MANUAL the sticks pass at the setpoint rate, not at the controller's T_c.
        """
        if self.mode.number is ModeNumber.MANUAL and self.armed_:
            self._command = self._control(now_s, None, None)
        target_n, target_d = self._command.n_rps, self._command.delta_rad
        if not self.armed_ or self.mode.number is ModeNumber.HOLD:
            target_n, target_d = 0.0, 0.0
        dt = 0.0 if self._sent_t is None else max(0.0, now_s - self._sent_t)
        self._sent_t = now_s
        dn = self.n_rate_rps_s * dt
        dd = self.rudder_rate_rad_s * dt
        if not self.armed_:
            self._sent_n, self._sent_d = 0.0, 0.0
        else:
            self._sent_n += max(-dn, min(dn, target_n - self._sent_n))
            self._sent_d += max(-dd, min(dd, target_d - self._sent_d))
        self._sent_n = max(self.vessel.n_min_rps, min(self.n_limit_rps, self._sent_n))
        self._sent_d = max(-self.rudder_limit_rad, min(self.rudder_limit_rad, self._sent_d))
        return ActuatorSetpoint(t=now_s, n_rps=self._sent_n, rudder_rad=self._sent_d,
                                armed=self.armed_)

    def safe_setpoint(self, now_s: float) -> ActuatorSetpoint:
        """Propeller stopped, rudder centred, disarmed: what shutdown sends."""
        return ActuatorSetpoint(t=now_s, n_rps=0.0, rudder_rad=0.0, armed=False)

    # ---- telemetry -----------------------------------------------------------------------------
    def telemetry(self) -> gv.Telemetry:
        """The current state for the ground-station streams."""
        return build_telemetry(self)


_BLOCKING_FAULTS = (ActuatorFault.ESTOP | ActuatorFault.MOTOR_OVERCURRENT
                    | ActuatorFault.RUDDER_OVERCURRENT | ActuatorFault.UNDERVOLTAGE
                    | ActuatorFault.RUDDER_STALL | ActuatorFault.RUDDER_SENSOR)
"""Faults that make the actuators untrustworthy: refuse arming, raise the failsafe."""


def _fix_type(q: FixQuality | None) -> int:
    return gv.FIX_NO_GPS if q is None else q.to_mavlink_fix_type()


def build_telemetry(core: VehicleCore) -> gv.Telemetry:
    """Sample the core into the link's Telemetry record."""
    now = core.now_s
    sol = core.nav.solution(now)
    report = core.last_report
    own = sol.own
    lat = lon = alt = math.nan
    geo = core.nav.ned_to_geodetic(own.x_m, own.y_m) if own is not None else None
    if geo is not None:
        lat, lon, alt = geo
    receivers = []
    for name in ("bow", "stern"):
        fix = sol.fix(name)
        if fix is None:
            receivers.append(gv.GnssReceiver())
            continue
        receivers.append(gv.GnssReceiver(
            fix_type=_fix_type(fix.quality), satellites=fix.num_sats,
            hdop=fix.hdop if fix.hdop is not None else math.nan,
            lat_deg=fix.lat_deg, lon_deg=fix.lon_deg, alt_m=fix.alt_m))
    tinfo = gv.TargetInfo()
    tt = core.tracker.track(now)
    tgeo = core.nav.ned_to_geodetic(tt.x_m, tt.y_m) if tt is not None else None
    if tt is not None and tgeo is not None and core.tracker.valid(now):
        tlat, tlon, _ = tgeo
        ident = str(core.tracker.target_id or "0")
        tinfo = gv.TargetInfo(valid=True, ident=int(ident) if ident.isdigit() else 0,
                              name=f"TGT{ident}"[:8], lat_deg=tlat, lon_deg=tlon,
                              heading_rad=tt.course_rad % (2 * math.pi), speed_mps=tt.speed_mps,
                              age_s=core.tracker.age_s(now))
    sp = core._last_setpoint
    rng = bearing = math.nan
    if own is not None and tt is not None:
        rng = math.hypot(tt.x_m - own.x_m, tt.y_m - own.y_m)
        bearing = math.atan2(tt.y_m - own.y_m, tt.x_m - own.x_m) % (2 * math.pi)
    fb = core.feedback.value
    health = report.health if report else None
    fs = set(report.failsafes) if report else set()
    gnss_present = bool(core.cfg.gnss.bow.url or core.cfg.gnss.stern.url)
    return gv.Telemetry(
        lat_deg=lat, lon_deg=lon, alt_m=0.0 if math.isnan(alt) else alt,
        heading_rad=own.psi_rad % (2 * math.pi) if own else math.nan,
        yaw_rate_rad_s=own.r_rad_s if own else 0.0,
        ground_speed_mps=math.hypot(own.u_mps, own.v_mps) if own else math.nan,
        course_rad=(own.psi_rad + math.atan2(own.v_mps, own.u_mps)) % (2 * math.pi)
        if own else math.nan,
        u_mps=own.u_mps if own else math.nan, v_mps=own.v_mps if own else math.nan,
        gnss1=receivers[0], gnss2=receivers[1], target=tinfo,
        range_m=rng, d_opt_m=sp.d_opt_m if sp else math.nan,
        range_error_m=(rng - sp.d_opt_m) if sp else math.nan,
        target_bearing_rad=bearing,
        desired_heading_rad=sp.desired_heading_rad % (2 * math.pi) if sp else math.nan,
        desired_speed_mps=sp.desired_speed_mps if sp else math.nan,
        solve_ms=sp.solve_ms if sp else math.nan,
        prop_setpoint_rps=core._sent_n, rudder_setpoint_rad=core._sent_d,
        prop_measured_rps=fb.n_rps if fb else math.nan,
        rudder_measured_rad=fb.rudder_rad if fb else math.nan,
        prop_max_rps=core.n_limit_rps, rudder_max_rad=core.rudder_limit_rad,
        supply_voltage_v=fb.supply_v if fb else math.nan,
        health_gps=gv.SensorHealth(gnss_present, gnss_present, "GNSS" not in fs and
                                   health is not None and math.isfinite(health.fix_age_s)),
        health_heading=gv.SensorHealth(gnss_present, gnss_present, "Heading" not in fs and
                                       health is not None and
                                       math.isfinite(health.heading_age_s)),
        health_actuator=gv.SensorHealth(True, True, "Actuator" not in fs and fb is not None),
        health_target=gv.SensorHealth(True, True, "Target" not in fs and tinfo.valid),
        health_controller=gv.SensorHealth(True, True, "Controller" not in fs),
        prearm_ok=not core.prearm_failures(),
        failsafe=bool(fs),
        armed=core.armed_,
        custom_mode=int(core.mode.number),
    )
