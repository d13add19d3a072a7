"""`FakeVehicle`: a scriptable stand-in for the daemon behind the ground-station link.

Like httpx's MockTransport, it implements the real interface (`gcs_vehicle.Vehicle`) and
records what the link asked of it, so tests of the link (and of anything that drives a
link) need no daemon. It refuses arming without a GNSS fix, knows MANUAL, HOLD and FOLLOW,
and reports a boat and a target near Trondheim.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from autopilot.gcs.vehicle import (
    FIX_NONE,
    FIX_RTK_FIXED,
    MODE_FOLLOW,
    MODE_HOLD,
    MODE_MANUAL,
    GnssReceiver,
    Result,
    SensorHealth,
    TargetInfo,
    TargetReport,
    Telemetry,
)

DEFAULT_MODES: tuple[tuple[int, str], ...] = (
    (MODE_MANUAL, "MANUAL"), (MODE_HOLD, "HOLD"), (MODE_FOLLOW, "FOLLOW"))


@dataclass
class FakeVehicle:
    """A Vehicle whose state tests set directly; every request is recorded."""

    system_id: int = 1
    armed: bool = False
    custom_mode: int = MODE_HOLD
    has_fix: bool = True
    """False makes arming fail with 'PreArm: no GNSS fix' (and GPS health bad)."""
    mode_refusals: dict[int, str] = field(default_factory=dict)
    """Mode number -> reason the vehicle refuses to enter it."""
    mode_list: tuple[tuple[int, str], ...] = DEFAULT_MODES
    speed_limit_mps: float = math.inf
    follow_sysid: int = 0
    base_telemetry: Telemetry | None = None
    """Overrides the built-in scene when set."""
    arm_requests: list[tuple[bool, bool]] = field(default_factory=list)
    mode_requests: list[int] = field(default_factory=list)
    manual_inputs: list[tuple[float, float, float, float, int, float]] = field(
        default_factory=list)
    target_reports: list[TargetReport] = field(default_factory=list)
    gcs_heartbeats: list[tuple[int, float]] = field(default_factory=list)
    announce: Callable[[int, str], None] | None = None
    """Where refusals are announced (MAV_SEVERITY, text), as the daemon's core does."""

    def _refuse(self, severity: int, text: str) -> None:
        if self.announce is not None:
            self.announce(severity, text)

    def modes(self) -> list[tuple[int, str]]:
        """The selectable modes."""
        return list(self.mode_list)

    def request_arm(self, arm: bool, force: bool) -> Result:
        """Arm unless there is no fix (and not forced); disarm always."""
        self.arm_requests.append((arm, force))
        if arm and not force and not self.has_fix:
            self._refuse(2, "PreArm: no GNSS fix")  # MAV_SEVERITY_CRITICAL
            return False, "PreArm: no GNSS fix"
        self.armed = arm
        return True, ""

    def request_mode(self, number: int) -> Result:
        """Enter a known mode unless `mode_refusals` names it."""
        self.mode_requests.append(number)
        modes = dict(self.mode_list)
        if number not in modes:
            self._refuse(4, f"Mode change refused: unknown mode {number}")  # WARNING
            return False, f"unknown mode {number}"
        if number in self.mode_refusals:
            why = self.mode_refusals[number]
            self._refuse(4, f"Mode change to {modes[number]} failed: {why}")
            return False, why
        self.custom_mode = number
        return True, ""

    def set_follow_sysid(self, sysid: int) -> Result:
        """Record the followed system id; 0 stops following (HOLD)."""
        self.follow_sysid = sysid
        if sysid == 0 and self.custom_mode == MODE_FOLLOW:
            self.custom_mode = MODE_HOLD
        return True, ""

    def set_speed_limit(self, speed_mps: float) -> Result:
        """Accept any positive limit."""
        if not speed_mps > 0.0:
            return False, f"speed {speed_mps:g} m/s must be > 0"
        self.speed_limit_mps = speed_mps
        return True, ""

    def manual_control(self, x: float, y: float, z: float, r: float, source_sysid: int,
                       t_s: float) -> None:
        """Record one MANUAL_CONTROL sample."""
        self.manual_inputs.append((x, y, z, r, source_sysid, t_s))

    def on_target_message(self, report: TargetReport) -> None:
        """Record one target report."""
        self.target_reports.append(report)

    def on_gcs_heartbeat(self, sysid: int, t_s: float) -> None:
        """Record one ground-station heartbeat."""
        self.gcs_heartbeats.append((sysid, t_s))

    def telemetry(self) -> Telemetry:
        """The scene (or `base_telemetry`) with the current armed state, mode and fix."""
        base = self.base_telemetry or scene()
        if not self.has_fix:
            lost = GnssReceiver(fix_type=FIX_NONE, satellites=0)
            base = replace(base, gnss1=lost, gnss2=lost,
                           health_gps=SensorHealth(True, True, False), prearm_ok=False)
        return replace(base, armed=self.armed, custom_mode=self.custom_mode)


def scene() -> Telemetry:
    """A plausible snapshot: own ship 400 m astern of a target steaming north at 5 m/s."""
    lat, lon = 63.4400, 10.4000
    tgt_lat = lat + 400.0 / 111_320.0
    rx = GnssReceiver(fix_type=FIX_RTK_FIXED, satellites=17, hdop=0.7, vdop=1.1,
                      h_acc_m=0.02, v_acc_m=0.03, lat_deg=lat, lon_deg=lon, alt_m=0.5,
                      speed_mps=5.1, course_rad=0.02, yaw_rad=0.01)
    ok = SensorHealth(True, True, True)
    return Telemetry(
        lat_deg=lat, lon_deg=lon, alt_m=0.5, heading_rad=0.01, yaw_rate_rad_s=0.001,
        ground_speed_mps=5.1, course_rad=0.02, u_mps=5.0, v_mps=0.05,
        gnss1=rx, gnss2=replace(rx, lat_deg=lat - 1e-5),
        target=TargetInfo(valid=True, ident=42, name="TARGET", lat_deg=tgt_lat, lon_deg=lon,
                          heading_rad=0.0, speed_mps=5.0, age_s=0.4),
        range_m=400.0, d_opt_m=400.0, range_error_m=0.0, target_bearing_rad=0.0,
        desired_heading_rad=0.0, desired_speed_mps=5.0, solve_ms=3.2,
        prop_setpoint_rps=8.0, prop_measured_rps=7.9, rudder_setpoint_rad=math.radians(2.0),
        rudder_measured_rad=math.radians(1.8), prop_max_rps=16.0,
        rudder_max_rad=math.radians(35.0), supply_voltage_v=12.4,
        health_gps=ok, health_heading=ok, health_actuator=ok, health_target=ok,
        health_controller=ok, prearm_ok=True)
