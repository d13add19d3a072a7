"""The daemon's core, without I/O: inputs in, modes, arming, failsafes, the control step.

The async daemon (autopilot/daemon.py) feeds decoded messages in and pumps setpoints out;
everything that decides lives here, so a test walks every state × event without sockets.
The control step reads as its pipeline: sample → events → transition → control → publish.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

from autopilot.config import Config
from autopilot.eventlog import get_logger
from autopilot.failsafes import Action, FailsafeMonitor, Health, Settings
from autopilot.gcs import vehicle as gv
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
from autopilot.navigation import Navigator, NavSolution
from autopilot.params import ParamStore, consumer_fields
from autopilot.targets import TargetTracker, normalise_id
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
PREARM_REPEAT_S = 30.0
"""A standing pre-arm problem (a corrupt params file) is re-announced this often, disarmed."""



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
    """Modes, arming, failsafes and the control step (implements gcs.vehicle.Vehicle)."""

    def __init__(self, cfg: Config, vessel: Vessel, params: ParamStore,
                 announce: Announce | None = None,
                 origin: tuple[float, float, float] | None = None,
                 controller_overrides: dict[str, Any] | None = None) -> None:
        self.cfg = cfg
        self.vessel = vessel
        self.params = params
        self._announce_cb = announce
        self.log = get_logger("vehicle")
        self.nav = Navigator(cfg.gnss, origin=origin)
        self.tracker = TargetTracker(cfg.target)
        self._settings_memo: Settings | None = None
        """The failsafe settings as last built; dropped by every parameter change."""
        self._apply_to_inputs()
        self.feedback: Topic[ActuatorFeedback] = Topic("actuator_feedback", 10.0)
        self.gcs_heartbeat: Topic[int] = Topic("gcs_heartbeat", 1.0)
        self.monitor = FailsafeMonitor()
        self.armed_ = False
        self._state_listeners: list[Callable[[], None]] = []
        self.n_limit_rps = min(vessel.n_max_rps, cfg.actuators.n_max_rps)
        self.rudder_limit_rad = min(vessel.rudder_max_rad,
                                    math.radians(cfg.actuators.rudder_max_deg))
        self.n_rate_rps_s = min(vessel.n_rate_max_rps_s, cfg.actuators.n_rate_max_rps_s)
        self.rudder_rate_rad_s = min(vessel.rudder_rate_max_rad_s,
                                     math.radians(cfg.actuators.rudder_rate_max_deg_s))
        self.speed_limit_mps = math.inf
        """DO_CHANGE_SPEED's cap below SPD_MAX (none until one is given)."""
        self._overrides = dict(controller_overrides or {})
        """Controller settings that are not parameters (a scenario's [controller.<name>]):
        BompcParams fields for BOMPC, PidGains fields for the PID."""
        self.step_listeners: list[Callable[[StepReport], None]] = []
        self.controller: Controller = build_controller(
            cfg.control.controller, vessel, self._zone(), self._guidance(),
            **self._controller_fields())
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
        self._integrity_said_t = -math.inf
        self._integrity_said_gcs = 0
        self.logging_problem: Callable[[], str] = lambda: ""
        """What is wrong with the logs ("" when they are written): a pre-arm reason."""

    # ---- wiring ----------------------------------------------------------------------
    def _announce(self, severity: int, text: str, **context: Any) -> None:
        self.announced += 1
        self.log.info("announce", text=text, severity=severity, **context)
        if self._announce_cb is not None:
            self._announce_cb(severity, text)

    def _on_param_change(self, name: str, value: object) -> None:
        self._params_dirty = True
        self._settings_memo = None
        self.log.info("param_set", name=name, value=value)

    def _bompc_params(self) -> BompcParams:
        """BOMPC's tunables: the MPC_* parameters over the scenario's overrides, and the limits."""
        base = replace(BompcParams(), **self._overrides) if self._overrides else BompcParams()
        return replace(
            base, **consumer_fields("bompc", self.params.snapshot(), BompcParams),
            t_c_s=self.cfg.control.period_s, solver=self.cfg.control.solver,
            n_max_rps=self.n_limit_rps, rudder_max_rad=self.rudder_limit_rad,
            n_rate_max_rps_s=self.n_rate_rps_s, rudder_rate_max_rad_s=self.rudder_rate_rad_s,
        )

    def _controller_fields(self) -> dict[str, Any]:
        """The fields `mpc.controllers.build_controller` sets on the configured controller."""
        if self.cfg.control.controller == "pid":
            return {"dt_s": self.cfg.control.period_s, **self._overrides}
        params = self._bompc_params()
        return {f.name: getattr(params, f.name) for f in fields(params)}

    def _zone(self) -> Zone:
        """The tracking zone from the TRK_* parameters."""
        return Zone(**consumer_fields("zone", self.params.snapshot(), Zone))

    def _guidance(self) -> GuidanceParams:
        """The guidance from its parameters, its speed capped by DO_CHANGE_SPEED's limit."""
        g = GuidanceParams(**consumer_fields("guidance", self.params.snapshot(), GuidanceParams))
        return replace(g, speed_max_mps=min(g.speed_max_mps, self.speed_limit_mps))

    def _apply_params(self) -> None:
        """Parameter changes take effect at the next controller step, in every consumer."""
        if not self._params_dirty:
            return
        self._params_dirty = False
        c: Any = self.controller
        c.zone = self._zone()
        c.guidance = self._guidance()
        if isinstance(c, Bompc):
            c.set_params(self._bompc_params())
        self._apply_to_inputs()

    def _apply_to_inputs(self) -> None:
        """Navigation's and the tracker's parameters (timeouts, the followed system id)."""
        values = self.params.snapshot()
        for name, value in consumer_fields("navigation", values).items():
            setattr(self.nav, name, value)
        tracker = consumer_fields("tracker", values)
        self.tracker.lose_after_s = self.target_timeout_s(tracker["lose_after_s"])
        if self.tracker.source == "mavlink":  # FOLL_SYSID names a MAVLink system
            wanted = normalise_id(tracker["follow_sysid"])
            if wanted != self.tracker.follow_id:
                self.tracker.set_follow_id(wanted)

    def target_timeout_s(self, fs_tgt_tmo_s: float) -> float:
        """The Target failsafe's timeout: FS_TGT_TMO, but never under TRACK_TIMEOUT_PERIODS
        (3) of the source's report interval (a 0.2 Hz radar: 15 s, whatever FS_TGT_TMO says)."""
        return track_timeout_s(self.tracker.period_s, fs_tgt_tmo_s)

    def settings(self) -> Settings:
        """The failsafe settings from the FS_* parameters (the Target timeout ≥ 3 periods).

        Made again only after a parameter has changed (the target source's period is fixed
        by the config): the control step asks twice a step, and building them is most of a
        failsafe check.
        """
        if self._settings_memo is None:
            s = Settings(**consumer_fields("failsafe", self.params.snapshot(), Settings))
            self._settings_memo = replace(
                s, target_timeout_s=self.target_timeout_s(s.target_timeout_s))
        return self._settings_memo

    # ---- inputs (called by the daemon's I/O tasks) -------------------------------------------
    def on_gnss(self, msg: Any) -> None:
        """A decoded GNSS message from the bow or stern receiver."""
        self.nav.update(msg)

    def on_target_observation(self, obs: TargetObservation) -> None:
        """An AIS, radar or MAVLink observation of a contact."""
        # No navigation solution for a report that needs no own-ship position (an AIS or
        # MAVLink one: 5 Hz of MAVLink reports each made one).
        own = self._own_now(obs.t) if self.tracker.needs_own_position(obs) else None
        own_xy = (own.x_m, own.y_m) if own is not None else None
        self.tracker.update(obs, own_xy, self.nav.geodetic_to_ned)

    def on_actuator_feedback(self, fb: ActuatorFeedback) -> None:
        """A FEEDBACK frame from the STM32 board."""
        self.feedback.put(fb, fb.t)

    # ---- gcs.vehicle.Vehicle -------------------------------------------------------------------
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

    def add_state_listener(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` (no arguments, at once) whenever armed state or mode changes."""
        self._state_listeners.append(callback)

    def _state_changed(self) -> None:
        for callback in self._state_listeners:
            callback()

    def modes(self) -> list[tuple[int, str]]:
        """Every selectable mode."""
        return [(int(n), n.name) for n in self._modes]

    def prearm_failures(self) -> list[str]:
        """Why arming would be refused now (empty when it would pass)."""
        now = self.now_s
        sol = self.nav.solution(now)
        reasons = []
        fs = self.settings()
        if self.params.integrity_problem:
            reasons.append(self.params.integrity_problem)
        if not sol.fix_age_s <= fs.gnss_timeout_s:
            reasons.append("no GNSS fix")
        elif not sol.heading_age_s <= fs.heading_timeout_s:
            reasons.append("no heading")
        elif not sol.valid:
            reasons.append(f"navigation {sol.status}")
        if sol.conflict:
            reasons.append(f"GNSS conflict: {sol.conflict}")
        logging_problem = self.logging_problem()
        if logging_problem:
            reasons.append(f"logging degraded: {logging_problem}")
        fb = self.feedback
        if not fb.fresh(now, fs.actuator_timeout_s):
            reasons.append("no actuator link")
        elif fb.value is not None and fb.value.faults & _BLOCKING_FAULTS:
            reasons.append(f"actuator fault {ActuatorFault(fb.value.faults & _BLOCKING_FAULTS)!r}")
        return reasons

    def request_arm(self, arm: bool, force: bool) -> tuple[bool, str]:
        """Arm (after the pre-arm checks, unless forced) or disarm."""
        if not arm:
            if self.armed_:
                self.armed_ = False
                self._state_changed()
                self._announce(SEV_NOTICE, "Disarmed")
            return True, ""
        if self.armed_:
            return True, ""
        reasons = [] if force else self.prearm_failures()
        if reasons:  # the one announcement of the refusal: the link only acks it
            text = "PreArm: " + ", ".join(reasons)
            self._announce(SEV_CRITICAL, text, kind="arm_refused")
            return False, text
        self.armed_ = True
        self._state_changed()
        self._announce(SEV_NOTICE, "Armed" + (" (forced)" if force else ""), kind="armed")
        return True, ""

    def request_mode(self, number: int, reason: str = "GCS command") -> tuple[bool, str]:
        """Switch mode if the new mode's entry checks (`Mode.can_enter`) pass; a refusal is
        announced here, once, whoever asked."""
        try:
            target = self._modes[ModeNumber(number)]
        except (ValueError, KeyError):
            why = f"unknown mode {number}"
            self._announce(SEV_WARNING, f"Mode change refused: {why}")
            return False, why
        if target is self.mode:
            return True, ""
        sol = self.nav.solution(self.now_s)
        why = target.can_enter(sol.own is not None and sol.valid, self.tracker.valid(self.now_s))
        blocking = self.monitor.holding(target.number, self.settings())
        if not why and blocking:
            why = f"{', '.join(blocking)} failsafe active"
        if why:
            self._announce(SEV_WARNING, f"Mode change to {target.name} failed: {why}",
                           kind="mode_refused")
            return False, why
        self._set_mode(target, reason)
        return True, ""

    def _set_mode(self, target: Mode, reason: str) -> None:
        old = self.mode
        old.exit()
        self.mode = target
        target.enter(self._own_now(self.now_s))
        self._state_changed()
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

    def set_controller_overrides(self, overrides: dict[str, Any]) -> None:
        """Controller settings no parameter declares (a scenario's, in `autopilot sim`).
        BOMPC's sit under the MPC_* parameters and take effect at the next controller step;
        the PID takes its gains when it is built, so it is built anew with them."""
        self._overrides.update(overrides)
        self._params_dirty = True
        if overrides and not isinstance(self.controller, Bompc):
            follow = self._modes[ModeNumber.FOLLOW]
            self.controller = build_controller(
                self.cfg.control.controller, self.vessel, self._zone(), self._guidance(),
                **self._controller_fields())
            self._modes[ModeNumber.FOLLOW] = FollowMode(self.controller)
            if self.mode is follow:
                self.mode = self._modes[ModeNumber.FOLLOW]

    def keep_controller_params(self) -> None:
        """Take the controller's params as they stand as current: the next step does not
        rebuild them from the parameters (the simulator's controller-fault injector)."""
        self._params_dirty = False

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
        return self._own_of(self.nav.solution(t_s), t_s)

    def _own_of(self, sol: NavSolution, t_s: float) -> OwnShip | None:
        """The own ship of navigation's solution at ``t_s``, with the actuators' state now."""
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
        self._say_integrity(now_s)
        own, target, health = self._sample(now_s)
        events = self.monitor.update(health, self.settings())
        self._transition(events)
        command = self._control(now_s, own, target)
        return self._publish(now_s, command, own, target, health)

    def _say_integrity(self, now_s: float) -> None:
        """Announce a corrupt params file at start, to each newly heard GCS, and every 30 s."""
        problem = self.params.integrity_problem
        if not problem or self.armed_:
            return
        heard = self.gcs_heartbeat.count > 0 and self._integrity_said_gcs == 0
        if heard or now_s - self._integrity_said_t >= PREARM_REPEAT_S:
            self._integrity_said_t = now_s
            self._integrity_said_gcs = self.gcs_heartbeat.count
            self._announce(SEV_CRITICAL, f"PreArm: {problem}", kind="params_corrupt",
                           problem=problem)

    def _sample(self, now_s: float) -> tuple[OwnShip | None, TargetTrack | None, Health]:
        """Read every input with its age."""
        sol = self.nav.solution(now_s)
        own = self._own_of(sol, now_s) if sol.valid else None  # not a second solution(now_s)
        target = self.tracker.track(now_s)
        fb = self.feedback.value
        fault = False
        if fb is not None:
            fault = bool(fb.faults & _BLOCKING_FAULTS) or self._feedback_disagrees(fb, now_s)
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
            fix_conflict=bool(sol.conflict),
            target_age_s=self.tracker.age_s(now_s),
            actuator_age_s=self.feedback.age_s(now_s),
            actuator_fault=fault,
            gcs_age_s=self.gcs_heartbeat.age_s(now_s),
            gcs_seen=self.gcs_heartbeat.count > 0,
            controller_failures=self.controller.failures,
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
            if (ev.raised and ev.name == "Actuator" and self.armed_
                    and settings.actuator_disarm):
                self.armed_ = False  # HOLD and disarm: the board is not answering (FS_ACT_ACT)
                self._state_changed()
                self._announce(SEV_CRITICAL, "Disarmed: Actuator failsafe", kind="disarmed",
                               reason="failsafe: Actuator")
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

    # ---- read-only views for the daemon and the telemetry ----------------------------------
    @property
    def last_setpoint(self) -> Setpoint | None:
        """The controller's last setpoint used in FOLLOW (None before the first)."""
        return self._last_setpoint

    @property
    def sent_n_rps(self) -> float:
        """The propeller speed last sent to the board (rev/s)."""
        return self._sent_n

    @property
    def sent_rudder_rad(self) -> float:
        """The rudder angle last sent to the board (rad, + starboard)."""
        return self._sent_d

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
    # GPS_RAW_INT's yaw: the vessel's heading while it comes from the antennas themselves.
    gnss_yaw = own.psi_rad % (2 * math.pi) if own is not None and sol.status in (
        "dual", "relposned", "hdt") else math.nan
    for name in ("bow", "stern"):
        fix = sol.fix(name)
        if fix is None:
            receivers.append(gv.GnssReceiver())
            continue
        motion = core.nav.receiver_motion(name, now)
        receivers.append(gv.GnssReceiver(
            fix_type=_fix_type(fix.quality), satellites=fix.num_sats,
            hdop=fix.hdop if fix.hdop is not None else math.nan,
            h_acc_m=motion.h_acc_m, v_acc_m=motion.v_acc_m,
            lat_deg=fix.lat_deg, lon_deg=fix.lon_deg, alt_m=fix.alt_m,
            speed_mps=motion.sog_mps, course_rad=motion.cog_rad,
            vel_acc_mps=motion.speed_acc_mps, yaw_rad=gnss_yaw,
            yaw_acc_rad=motion.heading_std_rad if math.isfinite(gnss_yaw) else math.nan))
    tinfo = gv.TargetInfo()
    tt = core.tracker.track(now, with_forecast=False)  # the streams read the state only
    tgeo = core.nav.ned_to_geodetic(tt.x_m, tt.y_m) if tt is not None else None
    if tt is not None and tgeo is not None and core.tracker.valid(now):
        tlat, tlon, _ = tgeo
        ident = str(core.tracker.target_id or "0")
        tinfo = gv.TargetInfo(valid=True, ident=int(ident) if ident.isdigit() else 0,
                              name=f"SHIP{ident}"[:8], lat_deg=tlat, lon_deg=tlon,
                              heading_rad=tt.course_rad % (2 * math.pi), speed_mps=tt.speed_mps,
                              age_s=core.tracker.age_s(now))
    sp = core.last_setpoint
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
        prop_setpoint_rps=core.sent_n_rps, rudder_setpoint_rad=core.sent_rudder_rad,
        prop_measured_rps=fb.n_rps if fb else math.nan,
        rudder_measured_rad=fb.rudder_rad if fb else math.nan,
        prop_max_rps=core.n_limit_rps, rudder_max_rad=core.rudder_limit_rad,
        supply_voltage_v=fb.supply_v if fb else math.nan,
        health_gps=gv.SensorHealth(gnss_present, gnss_present, "GNSS" not in fs and
                                   "GNSS Conflict" not in fs and
                                   health is not None and math.isfinite(health.fix_age_s)),
        health_heading=gv.SensorHealth(gnss_present, gnss_present, "Heading" not in fs and
                                       health is not None and
                                       math.isfinite(health.heading_age_s)),
        health_actuator=gv.SensorHealth(True, True, "Actuator" not in fs and fb is not None),
        health_target=gv.SensorHealth(True, True, "Target" not in fs and tinfo.valid),
        health_controller=gv.SensorHealth(True, True, "Controller" not in fs),
        prearm_ok=not core.prearm_failures(),
        failsafe=bool(fs),
        armed=core.armed,
        custom_mode=int(core.mode.number),
    )
