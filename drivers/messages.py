"""Typed messages that the drivers produce and consume, shared by the whole daemon.

Every message is a frozen, slotted dataclass carrying ``t``: the event loop's ``loop.time()``
when its bytes were received (or when it was made, for outgoing messages). Units are SI
(m, s, rad, m/s, rev/s); latitude and longitude stay in degrees and say so in their names.
Angles are clockwise from true north in [0, 2π); the rudder angle is positive to starboard
(trailing edge to starboard, turning the ship to starboard), as δ in the MMG model.

Construction validates: a value that is NaN/inf or physically absurd (|lat| > 90, |lon| > 180,
speed > 100 m/s, an angle outside [0, 2π), ...) raises `InvalidValueError`, so no message
anywhere in the daemon can hold one. Decoders count such frames as ``bad_values``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, IntFlag

from drivers.errors import InvalidValueError

TWO_PI = 2.0 * math.pi
SPEED_MAX_MPS = 100.0
"""Fastest speed over ground a message may carry; anything faster is a decode error."""
RUDDER_MAX_RAD = math.pi / 2.0
"""Largest rudder angle magnitude a message may carry (90°)."""
N_MAX_RPS = 300.0
"""Largest propeller speed magnitude a message may carry (18 000 rpm)."""
TARGET_SOURCES = ("ais", "radar", "mavlink")
"""Allowed values of `TargetObservation.source`."""
KNOT_MPS = 1852.0 / 3600.0
"""One knot in m/s (exact: 1852 m per hour)."""


class FixQuality(IntEnum):
    """Quality of a GNSS position fix, best last."""

    NONE = 0
    SINGLE = 1
    DGPS = 2
    RTK_FLOAT = 3
    RTK_FIXED = 4

    def to_mavlink_fix_type(self) -> int:
        """Return the MAVLink GPS_FIX_TYPE for this quality (1 no fix ... 6 RTK fixed)."""
        return _MAVLINK_FIX_TYPE[self]


# MAVLink common.xml GPS_FIX_TYPE: NO_FIX=1, 3D_FIX=3, DGPS=4, RTK_FLOAT=5, RTK_FIXED=6.
_MAVLINK_FIX_TYPE = {
    FixQuality.NONE: 1,
    FixQuality.SINGLE: 3,
    FixQuality.DGPS: 4,
    FixQuality.RTK_FLOAT: 5,
    FixQuality.RTK_FIXED: 6,
}


class ActuatorFault(IntFlag):
    """Fault bits reported by the STM32 actuator board (FEEDBACK ``faults``, u16).

    Bits 11-15 are reserved: boards send 0, hosts keep (and show) any they receive.
    """

    ESTOP = 1 << 0
    """Emergency-stop input active: outputs held safe whatever the setpoint."""
    MOTOR_OVERCURRENT = 1 << 1
    """Propeller motor current above its limit; the board is limiting or has cut drive."""
    RUDDER_OVERCURRENT = 1 << 2
    """Rudder actuator current above its limit."""
    UNDERVOLTAGE = 1 << 3
    """Supply below the board's minimum operating voltage."""
    OVERVOLTAGE = 1 << 4
    """Supply above the board's maximum operating voltage."""
    RPM_SENSOR = 1 << 5
    """Shaft speed sensor missing or implausible; measured n is not trustworthy."""
    RUDDER_SENSOR = 1 << 6
    """Rudder angle sensor out of range; measured rudder angle is not trustworthy."""
    RUDDER_STALL = 1 << 7
    """Rudder is not reaching its setpoint (tracking error held too long)."""
    OVERTEMPERATURE = 1 << 8
    """Driver stage too hot; the board is derating."""
    RX_ERRORS = 1 << 9
    """The board dropped corrupt frames (bad CRC/length/id) in the last second."""
    MCU_RESET = 1 << 10
    """The last MCU reset was not power-on (watchdog, brown-out); latched until power cycle."""


class BoardNode(IntEnum):
    """Who sent a HEARTBEAT on the STM32 link."""

    HOST = 0
    BOARD = 1


_isfinite = math.isfinite


# The messages made at the sensors' and the board's rates (GNSS fixes, setpoints, feedback)
# test every field in one expression first, the usual case of a valid message; only when
# that fails (or meets a type it cannot compare) do the per-field checks run, in order, and
# say which field is wrong. The one test only ever accepts what the checks accept
# (tests/drivers/test_messages.py holds each class's two paths to the same verdict).


def _check_t(t: float) -> None:
    """Reject a non-finite timestamp."""
    if not math.isfinite(t):
        raise InvalidValueError(f"timestamp t={t!r} is not finite")


def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    """Reject a value that is not finite or lies outside [lo, hi]."""
    if not (math.isfinite(value) and lo <= value <= hi):
        raise InvalidValueError(f"{name}={value!r} outside [{lo}, {hi}]")


def _check_optional_range(name: str, value: float | None, lo: float, hi: float) -> None:
    """Like `_check_range`, but None passes."""
    if value is not None:
        _check_range(name, value, lo, hi)


def _check_angle(name: str, value: float | None) -> None:
    """Reject an angle that is not finite or not in [0, 2π); None passes."""
    if value is not None and not (math.isfinite(value) and 0.0 <= value < TWO_PI):
        raise InvalidValueError(f"{name}={value!r} outside [0, 2π)")


def _check_name(name: str, value: str) -> None:
    """Reject an empty identifier string."""
    if not isinstance(value, str) or not value:
        raise InvalidValueError(f"{name}={value!r} must be a non-empty string")


def angle_from_deg(value_deg: float, name: str = "angle") -> float:
    """Convert a reported angle in degrees, required in [0, 360), to radians in [0, 2π)."""
    if not (math.isfinite(value_deg) and 0.0 <= value_deg < 360.0):
        raise InvalidValueError(f"{name}={value_deg!r}° outside [0, 360)")
    return min(math.radians(value_deg), math.nextafter(TWO_PI, 0.0))


def wrap_2pi(angle_rad: float) -> float:
    """Wrap a finite angle into [0, 2π) (never returns 2π through rounding)."""
    wrapped = angle_rad % TWO_PI
    return 0.0 if wrapped >= TWO_PI else wrapped


def deg_0_360(angle_rad: float, decimals: int) -> float:
    """Express an angle in degrees rounded to ``decimals``, wrapped so 360 becomes 0."""
    value = round(math.degrees(wrap_2pi(angle_rad)), decimals)
    return 0.0 if value >= 360.0 else value


@dataclass(frozen=True, slots=True)
class GnssPosition:
    """A position fix from one GNSS receiver (NMEA GGA or UBX NAV-PVT); only sent with a fix."""

    t: float
    receiver: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    """Height above mean sea level (GGA altitude, NAV-PVT hMSL)."""
    quality: FixQuality
    num_sats: int
    hdop: float | None
    """Horizontal dilution of precision (GGA); None where the protocol has none (NAV-PVT)."""
    fix_time_s: float | None
    """UTC time of day of the fix as the receiver reports it, s since midnight; None if unknown."""
    h_acc_m: float | None = None
    """Horizontal accuracy estimate the receiver reports with the fix (NAV-PVT hAcc); else None."""
    v_acc_m: float | None = None
    """Vertical accuracy estimate (NAV-PVT vAcc); None where the protocol has none (GGA)."""

    def __post_init__(self) -> None:
        """Validate ranges (all at once, then field by field if that fails)."""
        try:
            if (_isfinite(self.t) and type(self.receiver) is str and self.receiver
                    and -90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 180.0
                    and -1.0e4 <= self.alt_m <= 1.0e5 and type(self.quality) is FixQuality
                    and 0 <= self.num_sats <= 255
                    and (self.hdop is None or 0.0 <= self.hdop <= 100.0)
                    and (self.fix_time_s is None or 0.0 <= self.fix_time_s <= 86401.0)
                    and (self.h_acc_m is None or 0.0 <= self.h_acc_m <= 1.0e7)
                    and (self.v_acc_m is None or 0.0 <= self.v_acc_m <= 1.0e7)):
                return
        except TypeError:
            pass
        self._check()

    def _check(self) -> None:
        """Each field in turn: raise `InvalidValueError` naming the first that is wrong."""
        _check_t(self.t)
        _check_name("receiver", self.receiver)
        _check_range("lat_deg", self.lat_deg, -90.0, 90.0)
        _check_range("lon_deg", self.lon_deg, -180.0, 180.0)
        _check_range("alt_m", self.alt_m, -1.0e4, 1.0e5)
        if not isinstance(self.quality, FixQuality):
            raise InvalidValueError(f"quality={self.quality!r} is not a FixQuality")
        _check_range("num_sats", self.num_sats, 0, 255)
        _check_optional_range("hdop", self.hdop, 0.0, 100.0)
        _check_optional_range("fix_time_s", self.fix_time_s, 0.0, 86401.0)
        _check_optional_range("h_acc_m", self.h_acc_m, 0.0, 1.0e7)
        _check_optional_range("v_acc_m", self.v_acc_m, 0.0, 1.0e7)


@dataclass(frozen=True, slots=True)
class GnssVelocity:
    """Velocity over ground from one GNSS receiver (RMC, VTG or NAV-PVT)."""

    t: float
    receiver: str
    sog_mps: float
    cog_rad: float | None
    """Course over ground; None when the receiver does not report one."""
    vel_n_mps: float | None
    """North component, where the protocol gives components (NAV-PVT); else None."""
    vel_e_mps: float | None
    """East component, where the protocol gives components (NAV-PVT); else None."""
    speed_acc_mps: float | None = None
    """Speed accuracy estimate (NAV-PVT sAcc); None where the protocol has none."""

    def __post_init__(self) -> None:
        """Validate ranges (all at once, then field by field if that fails)."""
        try:
            if (_isfinite(self.t) and type(self.receiver) is str and self.receiver
                    and 0.0 <= self.sog_mps <= SPEED_MAX_MPS
                    and (self.cog_rad is None or 0.0 <= self.cog_rad < TWO_PI)
                    and (self.vel_n_mps is None
                         or -SPEED_MAX_MPS <= self.vel_n_mps <= SPEED_MAX_MPS)
                    and (self.vel_e_mps is None
                         or -SPEED_MAX_MPS <= self.vel_e_mps <= SPEED_MAX_MPS)
                    and (self.speed_acc_mps is None or 0.0 <= self.speed_acc_mps <= 1.0e5)):
                return
        except TypeError:
            pass
        self._check()

    def _check(self) -> None:
        """Each field in turn: raise `InvalidValueError` naming the first that is wrong."""
        _check_t(self.t)
        _check_name("receiver", self.receiver)
        _check_range("sog_mps", self.sog_mps, 0.0, SPEED_MAX_MPS)
        _check_angle("cog_rad", self.cog_rad)
        _check_optional_range("vel_n_mps", self.vel_n_mps, -SPEED_MAX_MPS, SPEED_MAX_MPS)
        _check_optional_range("vel_e_mps", self.vel_e_mps, -SPEED_MAX_MPS, SPEED_MAX_MPS)
        _check_optional_range("speed_acc_mps", self.speed_acc_mps, 0.0, 1.0e5)


@dataclass(frozen=True, slots=True)
class GnssHeading:
    """True heading from a GNSS receiver: NMEA HDT, or UBX NAV-RELPOSNED moving-base baseline.

    For NAV-RELPOSNED this is the heading of the baseline vector (base antenna → rover
    antenna); turning it into the hull heading (antenna mounting offset) is navigation's job.
    """

    t: float
    receiver: str
    heading_rad: float
    source: str
    """Where it came from: ``"hdt"`` or ``"ubx-relposned"``."""
    baseline_m: float | None
    """Antenna baseline length (NAV-RELPOSNED); None for HDT."""
    quality: FixQuality | None = None
    """Carrier solution behind the heading (RTK_FLOAT / RTK_FIXED); None if not reported."""
    std_rad: float | None = None
    """Heading accuracy estimate (NAV-RELPOSNED accHeading); None if not reported."""

    def __post_init__(self) -> None:
        """Validate ranges."""
        _check_t(self.t)
        _check_name("receiver", self.receiver)
        _check_angle("heading_rad", self.heading_rad)
        _check_name("source", self.source)
        _check_optional_range("baseline_m", self.baseline_m, 0.0, 1.0e4)
        if self.quality is not None and not isinstance(self.quality, FixQuality):
            raise InvalidValueError(f"quality={self.quality!r} is not a FixQuality")
        _check_optional_range("std_rad", self.std_rad, 0.0, TWO_PI)


@dataclass(frozen=True, slots=True)
class GnssAccuracy:
    """Position error estimate, 1σ, from NMEA GST."""

    t: float
    receiver: str
    std_north_m: float
    std_east_m: float
    std_alt_m: float

    def __post_init__(self) -> None:
        """Validate ranges (all at once, then field by field if that fails)."""
        try:
            if (_isfinite(self.t) and type(self.receiver) is str and self.receiver
                    and 0.0 <= self.std_north_m <= 1.0e5 and 0.0 <= self.std_east_m <= 1.0e5
                    and 0.0 <= self.std_alt_m <= 1.0e5):
                return
        except TypeError:
            pass
        self._check()

    def _check(self) -> None:
        """Each field in turn: raise `InvalidValueError` naming the first that is wrong."""
        _check_t(self.t)
        _check_name("receiver", self.receiver)
        _check_range("std_north_m", self.std_north_m, 0.0, 1.0e5)
        _check_range("std_east_m", self.std_east_m, 0.0, 1.0e5)
        _check_range("std_alt_m", self.std_alt_m, 0.0, 1.0e5)


GnssMessage = GnssPosition | GnssVelocity | GnssHeading | GnssAccuracy


@dataclass(frozen=True, slots=True)
class TargetObservation:
    """One observation of another vessel: an AIS report, a radar track, or a MAVLink vehicle.

    Only what the source reported is set; the rest is None (an AIS static report carries just
    the name, a radar TTM range and bearing, a TLL or AIS position report lat/lon).
    """

    t: float
    source: str
    """``"ais"``, ``"radar"`` or ``"mavlink"``."""
    target_id: str
    """Source-specific id: MMSI (AIS), radar target number, MAVLink system id."""
    lat_deg: float | None = None
    lon_deg: float | None = None
    range_m: float | None = None
    """Distance from own ship (radar TTM)."""
    bearing_rad: float | None = None
    """True bearing from own ship (radar TTM)."""
    sog_mps: float | None = None
    cog_rad: float | None = None
    heading_rad: float | None = None
    name: str | None = None

    def __post_init__(self) -> None:
        """Validate ranges."""
        _check_t(self.t)
        if self.source not in TARGET_SOURCES:
            raise InvalidValueError(f"source={self.source!r} not one of {TARGET_SOURCES}")
        _check_name("target_id", self.target_id)
        if (self.lat_deg is None) != (self.lon_deg is None):
            raise InvalidValueError("lat_deg and lon_deg must both be set or both be None")
        _check_optional_range("lat_deg", self.lat_deg, -90.0, 90.0)
        _check_optional_range("lon_deg", self.lon_deg, -180.0, 180.0)
        _check_optional_range("range_m", self.range_m, 0.0, 1.0e6)
        _check_angle("bearing_rad", self.bearing_rad)
        _check_optional_range("sog_mps", self.sog_mps, 0.0, SPEED_MAX_MPS)
        _check_angle("cog_rad", self.cog_rad)
        _check_angle("heading_rad", self.heading_rad)
        if self.name is not None and not isinstance(self.name, str):
            raise InvalidValueError(f"name={self.name!r} is not a string")


@dataclass(frozen=True, slots=True)
class ActuatorSetpoint:
    """What the host asks of the propeller and rudder (STM32 SETPOINT)."""

    t: float
    n_rps: float
    """Propeller speed, rev/s, positive ahead."""
    rudder_rad: float
    """Rudder angle, positive to starboard."""
    armed: bool
    """False: the board holds its safe state (propeller stopped, rudder centred)."""
    seq: int = 0
    """Wire sequence number (0-255) when decoded from a frame; 0 when made by the host."""

    def __post_init__(self) -> None:
        """Validate ranges (all at once, then field by field if that fails)."""
        try:
            if (_isfinite(self.t) and -N_MAX_RPS <= self.n_rps <= N_MAX_RPS
                    and -RUDDER_MAX_RAD <= self.rudder_rad <= RUDDER_MAX_RAD
                    and 0 <= self.seq <= 255):
                return
        except TypeError:
            pass
        self._check()

    def _check(self) -> None:
        """Each field in turn: raise `InvalidValueError` naming the first that is wrong."""
        _check_t(self.t)
        _check_range("n_rps", self.n_rps, -N_MAX_RPS, N_MAX_RPS)
        _check_range("rudder_rad", self.rudder_rad, -RUDDER_MAX_RAD, RUDDER_MAX_RAD)
        _check_range("seq", self.seq, 0, 255)


@dataclass(frozen=True, slots=True)
class ActuatorFeedback:
    """What the STM32 board measured and what state it is in (STM32 FEEDBACK)."""

    t: float
    n_rps: float
    """Measured propeller speed, rev/s, positive ahead."""
    rudder_rad: float
    """Measured rudder angle, positive to starboard."""
    supply_v: float
    faults: ActuatorFault
    armed: bool = False
    """The board is applying setpoints (not in its safe state)."""
    watchdog_tripped: bool = False
    """No valid setpoint for 0.5 s: the board has stopped the propeller and centred the rudder."""
    setpoint_seq: int = 0
    """Sequence number of the last valid SETPOINT the board accepted."""

    def __post_init__(self) -> None:
        """Validate ranges (all at once, then field by field if that fails)."""
        try:
            if (_isfinite(self.t) and -N_MAX_RPS <= self.n_rps <= N_MAX_RPS
                    and -RUDDER_MAX_RAD <= self.rudder_rad <= RUDDER_MAX_RAD
                    and 0.0 <= self.supply_v <= 65.535 and 0 <= int(self.faults) <= 0xFFFF
                    and 0 <= self.setpoint_seq <= 255):
                return
        except (TypeError, ValueError):
            pass
        self._check()

    def _check(self) -> None:
        """Each field in turn: raise `InvalidValueError` naming the first that is wrong."""
        _check_t(self.t)
        _check_range("n_rps", self.n_rps, -N_MAX_RPS, N_MAX_RPS)
        _check_range("rudder_rad", self.rudder_rad, -RUDDER_MAX_RAD, RUDDER_MAX_RAD)
        _check_range("supply_v", self.supply_v, 0.0, 65.535)
        _check_range("faults", int(self.faults), 0, 0xFFFF)
        _check_range("setpoint_seq", self.setpoint_seq, 0, 255)


@dataclass(frozen=True, slots=True)
class BoardHeartbeat:
    """Liveness of one end of the STM32 link (sent both ways at 1 Hz)."""

    t: float
    node: BoardNode
    uptime_s: float
    protocol_version: int

    def __post_init__(self) -> None:
        """Validate ranges."""
        _check_t(self.t)
        if not isinstance(self.node, BoardNode):
            raise InvalidValueError(f"node={self.node!r} is not a BoardNode")
        _check_range("uptime_s", self.uptime_s, 0.0, 2.0**32 / 1000.0)
        _check_range("protocol_version", self.protocol_version, 0, 255)


Stm32Message = ActuatorSetpoint | ActuatorFeedback | BoardHeartbeat
