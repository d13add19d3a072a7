"""What the ground-station link needs from the daemon: the `Vehicle` protocol and its data.

The link is MAVLink on one side and this small, explicit interface on the other. Every
quantity is SI (m, s, rad, rad/s, rev/s, V) and NaN means "unknown"; degrees and MAVLink
integer scalings exist only inside autopilot/gcs/streams.py. Every method is synchronous and
called on the event loop's thread; a request returns at once with (ok, reason), and the
reason is what the operator reads in the ground station's message panel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

NAN = math.nan

# ArduPilot Rover's mode numbers; reusing them makes every existing tool show the right name.
MODE_MANUAL = 0
MODE_HOLD = 4
MODE_FOLLOW = 6

# MAVLink GPS_FIX_TYPE values the receivers report.
FIX_NO_GPS = 0
FIX_NONE = 1
FIX_2D = 2
FIX_3D = 3
FIX_DGPS = 4
FIX_RTK_FLOAT = 5
FIX_RTK_FIXED = 6


@dataclass(frozen=True, slots=True)
class SensorHealth:
    """A subsystem as SYS_STATUS reports it: fitted, switched on, and working."""

    present: bool = False
    enabled: bool = False
    healthy: bool = False


@dataclass(frozen=True, slots=True)
class GnssReceiver:
    """One GNSS receiver's latest fix, as GPS_RAW_INT / GPS2_RAW carry it."""

    fix_type: int = FIX_NO_GPS
    """MAVLink GPS_FIX_TYPE: 0 no GPS, 1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed."""
    satellites: int = 255
    """Satellites used; 255 = unknown."""
    hdop: float = NAN
    """Horizontal dilution of precision (the MAVLink 'eph' field is HDOP × 100)."""
    vdop: float = NAN
    h_acc_m: float = NAN
    """Horizontal position uncertainty (1σ)."""
    v_acc_m: float = NAN
    lat_deg: float = NAN
    lon_deg: float = NAN
    alt_m: float = NAN
    """Altitude above mean sea level."""
    speed_mps: float = NAN
    """Speed over ground."""
    course_rad: float = NAN
    """Course over ground, clockwise from true north."""
    vel_acc_mps: float = NAN
    """Speed uncertainty."""
    yaw_rad: float = NAN
    """The vessel's heading from the dual-antenna (moving-baseline) solution, if there is one."""
    yaw_acc_rad: float = NAN
    """Uncertainty of `yaw_rad`."""


@dataclass(frozen=True, slots=True)
class TargetInfo:
    """The target vessel as the ground station's map shows it (ADSB_VEHICLE / AIS_VESSEL)."""

    valid: bool = False
    ident: int = 0
    """ICAO address / MMSI / MAVLink system id: whatever identifies it at its source."""
    name: str = ""
    """Call sign or name (ADSB shows 8 characters, AIS 20)."""
    lat_deg: float = NAN
    lon_deg: float = NAN
    alt_m: float = 0.0
    heading_rad: float = NAN
    """Course of the target over ground (its track), clockwise from north."""
    speed_mps: float = NAN
    age_s: float = 0.0
    """Time since the target was last observed."""


@dataclass(frozen=True, slots=True)
class Telemetry:
    """Everything the telemetry streams report, sampled once per stream tick."""

    # own ship
    lat_deg: float = NAN
    lon_deg: float = NAN
    alt_m: float = 0.0
    heading_rad: float = NAN
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    ground_speed_mps: float = NAN
    course_rad: float = NAN
    u_mps: float = NAN
    """Surge speed through the water (body x)."""
    v_mps: float = NAN
    """Sway speed (body y, starboard)."""
    gnss1: GnssReceiver = field(default_factory=GnssReceiver)
    """The bow receiver (GPS_RAW_INT)."""
    gnss2: GnssReceiver = field(default_factory=GnssReceiver)
    """The stern receiver (GPS2_RAW)."""
    # target and guidance
    target: TargetInfo = field(default_factory=TargetInfo)
    range_m: float = NAN
    d_opt_m: float = NAN
    range_error_m: float = NAN
    """Range minus d_opt (positive: too far)."""
    target_bearing_rad: float = NAN
    """Bearing from own ship to the target, clockwise from north."""
    desired_heading_rad: float = NAN
    desired_speed_mps: float = NAN
    solve_ms: float = NAN
    # actuators
    prop_setpoint_rps: float = NAN
    prop_measured_rps: float = NAN
    rudder_setpoint_rad: float = NAN
    rudder_measured_rad: float = NAN
    prop_max_rps: float = NAN
    """Scale for SERVO_OUTPUT_RAW and VFR_HUD throttle; NaN sends neutral."""
    rudder_max_rad: float = math.radians(35.0)
    """Scale for SERVO_OUTPUT_RAW."""
    supply_voltage_v: float = NAN
    # state
    health_gps: SensorHealth = field(default_factory=SensorHealth)
    health_heading: SensorHealth = field(default_factory=SensorHealth)
    health_actuator: SensorHealth = field(default_factory=SensorHealth)
    health_target: SensorHealth = field(default_factory=SensorHealth)
    health_controller: SensorHealth = field(default_factory=SensorHealth)
    prearm_ok: bool = False
    """True when an arm request would pass its checks now (QGC's 'Ready To Arm')."""
    failsafe: bool = False
    """True while any failsafe is raised (HEARTBEAT system_status CRITICAL)."""
    armed: bool = False
    custom_mode: int = MODE_HOLD


@dataclass(frozen=True, slots=True)
class TargetReport:
    """A position report from the followed system (GLOBAL_POSITION_INT or FOLLOW_TARGET)."""

    t_s: float
    """Event-loop time of arrival."""
    system_id: int
    component_id: int
    source: str
    """'GLOBAL_POSITION_INT' or 'FOLLOW_TARGET'."""
    lat_deg: float
    lon_deg: float
    alt_m: float
    """Altitude above mean sea level (NaN if not sent)."""
    vel_n_mps: float = NAN
    vel_e_mps: float = NAN
    vel_d_mps: float = NAN
    heading_rad: float = NAN
    """The sender's heading (GLOBAL_POSITION_INT hdg; NaN when it sent 65535)."""
    sender_time_ms: int = 0
    """The sender's own timestamp (time_boot_ms or FOLLOW_TARGET timestamp)."""


Result = tuple[bool, str]
"""(accepted, reason shown to the operator when not)."""


@runtime_checkable
class Vehicle(Protocol):
    """The daemon as the ground-station link sees it."""

    @property
    def system_id(self) -> int:
        """MAVLink system id of this vehicle (1..254)."""
        ...

    @property
    def armed(self) -> bool:
        """True while the actuators may move (HEARTBEAT base_mode bit 128)."""
        ...

    @property
    def custom_mode(self) -> int:
        """The current mode's number (ArduPilot Rover numbering)."""
        ...

    def modes(self) -> list[tuple[int, str]]:
        """Every selectable mode as (number, name), e.g. [(0, 'MANUAL'), (4, 'HOLD'), ...]."""
        ...

    def request_arm(self, arm: bool, force: bool) -> Result:
        """Arm or disarm; `force` skips the pre-arm checks (param2 2989 or 21196).

        A refusal is announced by the vehicle ("PreArm: ..."), once; the link only acks it."""
        ...

    def request_mode(self, number: int) -> Result:
        """Switch to mode `number`; a refusal is announced by the vehicle, once."""
        ...

    def set_follow_sysid(self, sysid: int) -> Result:
        """MAV_CMD_DO_FOLLOW: follow MAVLink system `sysid`; 0 = stop following."""
        ...

    def set_speed_limit(self, speed_mps: float) -> Result:
        """MAV_CMD_DO_CHANGE_SPEED: limit the speed the guidance may ask for."""
        ...

    def manual_control(self, x: float, y: float, z: float, r: float, source_sysid: int,
                       t_s: float) -> None:
        """MANUAL_CONTROL from the active GCS, axes scaled to [-1, 1] (x fwd, y right, r yaw)."""
        ...

    def on_target_message(self, report: TargetReport) -> None:
        """A position report from the followed system (already filtered by FOLL_SYSID)."""
        ...

    def on_gcs_heartbeat(self, sysid: int, t_s: float) -> None:
        """A (signed, when signing is on) HEARTBEAT from a ground station."""
        ...

    def telemetry(self) -> Telemetry:
        """The current state for the telemetry streams."""
        ...
