"""Telemetry: the stream table, per-channel rates, and the messages built from `Telemetry`.

Every message is built with the generated dialect's message classes; this module only turns
SI values into MAVLink's integer scalings (degE7, mm, cm/s, cdeg) and its "unknown" markers.
Each stream's default rate is its SR_* parameter; MAV_CMD_SET_MESSAGE_INTERVAL overrides it
per channel (the requester's link) until the link goes away.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from autopilot import version_triple
from autopilot.gcs import dialect as mavlink
from autopilot.gcs.dialect_gen import DEFINITIONS_COMMIT
from autopilot.gcs.transport import Message
from autopilot.gcs.vehicle import GnssReceiver, SensorHealth, Telemetry, Vehicle
from autopilot.params import ParamStore

MAX_RATE_HZ = 50.0
UINT16_UNKNOWN = 65535


@dataclass(frozen=True, slots=True)
class Snapshot:
    """One sample of the vehicle for building messages."""

    telemetry: Telemetry
    armed: bool
    custom_mode: int
    time_boot_ms: int
    time_usec: int
    home: tuple[float, float, float] | None = None
    """(lat, lon, alt) of home once it is set (HOME_POSITION), else None."""


Builder = Callable[[Snapshot], list[Message]]


@dataclass(frozen=True, slots=True)
class Stream:
    """A periodic message: its id, the parameter holding its rate (None: fixed), builder."""

    msg_id: int
    param: str | None
    fixed_hz: float
    build: Builder


# --- scaling helpers -------------------------------------------------------------------


def _finite(x: float, default: float = 0.0) -> float:
    return x if math.isfinite(x) else default


def _clamp_int(x: float, lo: int, hi: int) -> int:
    return int(max(lo, min(hi, round(x))))


def _e7(deg: float) -> int:
    return _clamp_int(_finite(deg) * 1e7, -(2**31), 2**31 - 1)


def _mm(m: float) -> int:
    return _clamp_int(_finite(m) * 1000.0, -(2**31), 2**31 - 1)


def _cdeg360(rad: float, unknown: int = UINT16_UNKNOWN) -> int:
    """An angle as centidegrees in [0, 36000), or `unknown`."""
    if not math.isfinite(rad):
        return unknown
    return round(math.degrees(rad) % 360.0 * 100.0) % 36000


def _deg_int16(rad: float) -> int:
    """An angle as whole degrees in (-180, 180] for int16 fields (0 if unknown)."""
    if not math.isfinite(rad):
        return 0
    d = math.degrees(math.atan2(math.sin(rad), math.cos(rad)))
    return round(d)


def _wrap_pi(rad: float) -> float:
    return math.atan2(math.sin(rad), math.cos(rad)) if math.isfinite(rad) else 0.0


def _u16(x: float, scale: float = 1.0) -> int:
    """A non-negative quantity in a uint16 field, 65535 if unknown."""
    if not math.isfinite(x):
        return UINT16_UNKNOWN
    return _clamp_int(x * scale, 0, UINT16_UNKNOWN - 1)


def _u32_mm(m: float) -> int:
    return 0 if not math.isfinite(m) else _clamp_int(m * 1000.0, 0, 2**32 - 1)


def _name(text: str, size: int) -> bytes:
    return text.encode("ascii", "replace")[:size]


# --- stream builders -------------------------------------------------------------------

_SENSOR_BITS: tuple[tuple[str, int], ...] = (
    ("health_gps", mavlink.MAV_SYS_STATUS_SENSOR_GPS),
    ("health_heading", mavlink.MAV_SYS_STATUS_AHRS),
    ("health_actuator", mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS),
    ("health_target", mavlink.MAV_SYS_STATUS_SENSOR_PROXIMITY),
    ("health_controller", mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
     | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION),
)
"""Telemetry health field -> SYS_STATUS bits (documented in docs/gcs.md)."""


def sensor_bits(t: Telemetry) -> tuple[int, int, int]:
    """SYS_STATUS (present, enabled, health) bitmasks from the telemetry's health fields."""
    present = enabled = health = 0
    for field_name, bits in _SENSOR_BITS:
        h: SensorHealth = getattr(t, field_name)
        present |= bits if h.present else 0
        enabled |= bits if h.enabled else 0
        health |= bits if h.healthy else 0
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    present |= prearm
    enabled |= prearm
    health |= prearm if t.prearm_ok else 0
    # No geofence: its health bit set without present/enabled, as ArduPilot does, so that
    # MAVProxy's fence module does not announce a breach.
    health |= mavlink.MAV_SYS_STATUS_GEOFENCE
    if math.isfinite(t.supply_voltage_v):
        battery = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        present |= battery
        enabled |= battery
        health |= battery
    return present, enabled, health


def heartbeat(s: Snapshot) -> list[Message]:
    """HEARTBEAT: a boat, ArduPilot's autopilot id (Rover's personality), mode, armed, state."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if s.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if s.telemetry.failsafe:
        state = mavlink.MAV_STATE_CRITICAL
    elif s.armed:
        state = mavlink.MAV_STATE_ACTIVE
    else:
        state = mavlink.MAV_STATE_STANDBY
    return [mavlink.MAVLink_heartbeat_message(
        type=mavlink.MAV_TYPE_SURFACE_BOAT, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode=base, custom_mode=s.custom_mode, system_status=state, mavlink_version=3)]


def sys_status(s: Snapshot) -> list[Message]:
    """SYS_STATUS: health bits from the failsafe state, supply voltage."""
    t = s.telemetry
    present, enabled, health = sensor_bits(t)
    voltage_mv = _u16(t.supply_voltage_v, 1000.0)
    return [mavlink.MAVLink_sys_status_message(
        onboard_control_sensors_present=present, onboard_control_sensors_enabled=enabled,
        onboard_control_sensors_health=health, load=0, voltage_battery=voltage_mv,
        current_battery=-1, battery_remaining=-1, drop_rate_comm=0, errors_comm=0,
        errors_count1=0, errors_count2=0, errors_count3=0, errors_count4=0)]


def _gps_fields(g: GnssReceiver) -> dict[str, int]:
    return {
        "fix_type": _clamp_int(g.fix_type, 0, 8),
        "lat": _e7(g.lat_deg), "lon": _e7(g.lon_deg), "alt": _mm(g.alt_m),
        "eph": _u16(g.hdop, 100.0), "epv": _u16(g.vdop, 100.0),
        "vel": _u16(g.speed_mps, 100.0), "cog": _cdeg360(g.course_rad),
        "satellites_visible": _clamp_int(g.satellites, 0, 255),
        "h_acc": _u32_mm(g.h_acc_m), "v_acc": _u32_mm(g.v_acc_m),
        "vel_acc": _u32_mm(g.vel_acc_mps),
        "hdg_acc": 0 if not math.isfinite(g.yaw_acc_rad) else _clamp_int(
            math.degrees(g.yaw_acc_rad) * 1e5, 0, 2**32 - 1),
        # GPS yaw: 0 = not available, 36000 = north.
        "yaw": 0 if not math.isfinite(g.yaw_rad) else (_cdeg360(g.yaw_rad) or 36000),
    }


def gps_raw_int(s: Snapshot) -> list[Message]:
    """GPS_RAW_INT: the bow receiver."""
    return [mavlink.MAVLink_gps_raw_int_message(time_usec=s.time_usec,
                                                **_gps_fields(s.telemetry.gnss1))]


def gps2_raw(s: Snapshot) -> list[Message]:
    """GPS2_RAW: the stern receiver."""
    return [mavlink.MAVLink_gps2_raw_message(time_usec=s.time_usec, dgps_numch=0, dgps_age=0,
                                             **_gps_fields(s.telemetry.gnss2))]


def global_position_int(s: Snapshot) -> list[Message]:
    """GLOBAL_POSITION_INT: own position, ground velocity (NED cm/s), heading."""
    t = s.telemetry
    sog, cog = _finite(t.ground_speed_mps), _finite(t.course_rad)
    return [mavlink.MAVLink_global_position_int_message(
        time_boot_ms=s.time_boot_ms & 0xFFFFFFFF, lat=_e7(t.lat_deg), lon=_e7(t.lon_deg),
        alt=_mm(t.alt_m), relative_alt=0,
        vx=_clamp_int(sog * math.cos(cog) * 100.0, -32768, 32767),
        vy=_clamp_int(sog * math.sin(cog) * 100.0, -32768, 32767), vz=0,
        hdg=_cdeg360(t.heading_rad))]


def attitude(s: Snapshot) -> list[Message]:
    """ATTITUDE: roll, pitch, heading as yaw in (-π, π], yaw rate."""
    t = s.telemetry
    return [mavlink.MAVLink_attitude_message(
        time_boot_ms=s.time_boot_ms & 0xFFFFFFFF, roll=_finite(t.roll_rad),
        pitch=_finite(t.pitch_rad), yaw=_wrap_pi(t.heading_rad), rollspeed=0.0,
        pitchspeed=0.0, yawspeed=_finite(t.yaw_rate_rad_s))]


def _throttle_fraction(t: Telemetry) -> float:
    n = t.prop_measured_rps if math.isfinite(t.prop_measured_rps) else t.prop_setpoint_rps
    if not (math.isfinite(n) and math.isfinite(t.prop_max_rps) and t.prop_max_rps > 0):
        return 0.0
    return max(-1.0, min(1.0, n / t.prop_max_rps))


def vfr_hud(s: Snapshot) -> list[Message]:
    """VFR_HUD: speed through the water as 'airspeed', ground speed, heading, throttle %."""
    t = s.telemetry
    heading_deg = _cdeg360(t.heading_rad, 0) // 100
    return [mavlink.MAVLink_vfr_hud_message(
        airspeed=_finite(t.u_mps, _finite(t.ground_speed_mps)),
        groundspeed=_finite(t.ground_speed_mps), heading=heading_deg,
        throttle=_clamp_int(abs(_throttle_fraction(t)) * 100.0, 0, 100),
        alt=_finite(t.alt_m), climb=0.0)]


def _pwm(fraction: float) -> int:
    return _clamp_int(1500.0 + 500.0 * max(-1.0, min(1.0, fraction)), 1000, 2000)


def servo_output_raw(s: Snapshot) -> list[Message]:
    """SERVO_OUTPUT_RAW: rudder on servo 1, propeller on servo 3 (Rover), normalised PWM."""
    t = s.telemetry
    rud = t.rudder_measured_rad if math.isfinite(t.rudder_measured_rad) else \
        t.rudder_setpoint_rad
    rud_frac = _finite(rud) / t.rudder_max_rad if t.rudder_max_rad > 0 else 0.0
    return [mavlink.MAVLink_servo_output_raw_message(
        time_usec=s.time_usec & 0xFFFFFFFF, port=0, servo1_raw=_pwm(rud_frac), servo2_raw=0,
        servo3_raw=_pwm(_throttle_fraction(t)), servo4_raw=0, servo5_raw=0, servo6_raw=0,
        servo7_raw=0, servo8_raw=0)]


def nav_controller_output(s: Snapshot) -> list[Message]:
    """NAV_CONTROLLER_OUTPUT: desired heading, bearing to target, range as wp_dist."""
    t = s.telemetry
    aspd_error = t.desired_speed_mps - t.u_mps
    return [mavlink.MAVLink_nav_controller_output_message(
        nav_roll=0.0, nav_pitch=0.0, nav_bearing=_deg_int16(t.desired_heading_rad),
        target_bearing=_deg_int16(t.target_bearing_rad),
        wp_dist=0 if not math.isfinite(t.range_m) else _clamp_int(t.range_m, 0, 65535),
        alt_error=0.0, aspd_error=_finite(aspd_error), xtrack_error=0.0)]


NAMED_VALUES: tuple[tuple[str, Callable[[Telemetry], float]], ...] = (
    ("RANGE_M", lambda t: t.range_m),
    ("D_OPT_M", lambda t: t.d_opt_m),
    ("RNG_ERR_M", lambda t: t.range_error_m),
    ("SOLVE_MS", lambda t: t.solve_ms),
    ("N_SP_RPS", lambda t: t.prop_setpoint_rps),
    ("N_RPS", lambda t: t.prop_measured_rps),
    ("RUD_SP_DEG", lambda t: math.degrees(t.rudder_setpoint_rad)),
    ("RUD_DEG", lambda t: math.degrees(t.rudder_measured_rad)),
)
"""NAMED_VALUE_FLOAT names (≤ 10 characters, unit in the name) and their values."""


def named_value_floats(s: Snapshot) -> list[Message]:
    """NAMED_VALUE_FLOAT for each finite value in NAMED_VALUES."""
    out: list[Message] = []
    for name, get in NAMED_VALUES:
        value = get(s.telemetry)
        if math.isfinite(value):
            out.append(mavlink.MAVLink_named_value_float_message(
                time_boot_ms=s.time_boot_ms & 0xFFFFFFFF, name=_name(name, 10), value=value))
    return out


def adsb_vehicle(s: Snapshot) -> list[Message]:
    """ADSB_VEHICLE: the target on the map as a surface vehicle (nothing while it is invalid)."""
    tgt = s.telemetry.target
    if not (tgt.valid and math.isfinite(tgt.lat_deg) and math.isfinite(tgt.lon_deg)):
        return []
    # No VALID_ALTITUDE: a ship has no altitude to report.
    flags = mavlink.ADSB_FLAGS_VALID_COORDS
    if math.isfinite(tgt.heading_rad):
        flags |= mavlink.ADSB_FLAGS_VALID_HEADING
    if math.isfinite(tgt.speed_mps):
        flags |= mavlink.ADSB_FLAGS_VALID_VELOCITY
    if tgt.name:
        flags |= mavlink.ADSB_FLAGS_VALID_CALLSIGN
    return [mavlink.MAVLink_adsb_vehicle_message(
        ICAO_address=tgt.ident & 0xFFFFFFFF, lat=_e7(tgt.lat_deg), lon=_e7(tgt.lon_deg),
        altitude_type=mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC, altitude=_mm(tgt.alt_m),
        heading=_cdeg360(tgt.heading_rad, 0), hor_velocity=_u16(tgt.speed_mps, 100.0) % 65535,
        ver_velocity=0, callsign=_name(tgt.name, 8),
        emitter_type=mavlink.ADSB_EMITTER_TYPE_SERVICE_SURFACE,
        tslc=_clamp_int(_finite(tgt.age_s), 0, 255), flags=flags, squawk=0)]


def ais_vessel(s: Snapshot) -> list[Message]:
    """AIS_VESSEL: the target as a vessel (nothing while it is invalid)."""
    tgt = s.telemetry.target
    if not (tgt.valid and math.isfinite(tgt.lat_deg) and math.isfinite(tgt.lon_deg)):
        return []
    flags = 0
    if math.isfinite(tgt.heading_rad):
        flags |= mavlink.AIS_FLAGS_VALID_COG
    if math.isfinite(tgt.speed_mps):
        flags |= mavlink.AIS_FLAGS_VALID_VELOCITY
    if tgt.name:
        flags |= mavlink.AIS_FLAGS_VALID_NAME
    return [mavlink.MAVLink_ais_vessel_message(
        MMSI=tgt.ident & 0xFFFFFFFF, lat=_e7(tgt.lat_deg), lon=_e7(tgt.lon_deg),
        COG=_cdeg360(tgt.heading_rad, 36000), heading=36000,
        velocity=_u16(tgt.speed_mps, 100.0), turn_rate=-128,
        navigational_status=mavlink.AIS_NAV_STATUS_UNKNOWN,
        type=mavlink.AIS_TYPE_UNKNOWN, dimension_bow=0, dimension_stern=0, dimension_port=0,
        dimension_starboard=0, callsign=b"", name=_name(tgt.name, 20),
        tslc=_clamp_int(_finite(tgt.age_s), 0, 65535), flags=flags)]


def home_position_stream(s: Snapshot) -> list[Message]:
    """HOME_POSITION once home is set (nothing before)."""
    if s.home is None:
        return []
    return [home_position(*s.home, s.time_usec)]


def current_mode(s: Snapshot) -> list[Message]:
    """CURRENT_MODE (standard-modes protocol): our modes are all non-standard."""
    return [mavlink.MAVLink_current_mode_message(
        standard_mode=mavlink.MAV_STANDARD_MODE_NON_STANDARD, custom_mode=s.custom_mode,
        intended_custom_mode=s.custom_mode)]


HEARTBEAT_HZ = 1.0
HOME_POSITION_HZ = 0.2
"""HOME_POSITION's fixed default rate (SET_MESSAGE_INTERVAL changes it); also sent on change."""

STREAMS: tuple[Stream, ...] = (
    Stream(mavlink.MAVLINK_MSG_ID_HEARTBEAT, None, HEARTBEAT_HZ, heartbeat),
    Stream(mavlink.MAVLINK_MSG_ID_SYS_STATUS, "SR_SYS_STATUS", 0.0, sys_status),
    Stream(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, "SR_GPS_RAW", 0.0, gps_raw_int),
    Stream(mavlink.MAVLINK_MSG_ID_GPS2_RAW, "SR_GPS2_RAW", 0.0, gps2_raw),
    Stream(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "SR_GLOBAL_POS", 0.0,
           global_position_int),
    Stream(mavlink.MAVLINK_MSG_ID_ATTITUDE, "SR_ATTITUDE", 0.0, attitude),
    Stream(mavlink.MAVLINK_MSG_ID_VFR_HUD, "SR_VFR_HUD", 0.0, vfr_hud),
    Stream(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, "SR_SERVO_OUT", 0.0, servo_output_raw),
    Stream(mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, "SR_NAV_CTRL", 0.0,
           nav_controller_output),
    Stream(mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, "SR_NAMED_VAL", 0.0, named_value_floats),
    Stream(mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE, "SR_ADSB", 0.0, adsb_vehicle),
    Stream(mavlink.MAVLINK_MSG_ID_AIS_VESSEL, "SR_AIS", 0.0, ais_vessel),
    Stream(mavlink.MAVLINK_MSG_ID_CURRENT_MODE, "SR_CURR_MODE", 0.0, current_mode),
    Stream(mavlink.MAVLINK_MSG_ID_HOME_POSITION, None, HOME_POSITION_HZ, home_position_stream),
)
STREAM_BY_ID: dict[int, Stream] = {s.msg_id: s for s in STREAMS}


# --- one-shot messages -----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class VersionInfo:
    """What AUTOPILOT_VERSION reports about this software and board."""

    major: int = version_triple()[0]
    minor: int = version_triple()[1]
    patch: int = version_triple()[2]
    vendor_id: int = 0
    product_id: int = 0
    uid: int = 0
    git_hash: bytes = b""
    """First 8 bytes of the build's git hash, if known (flight_custom_version)."""


CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
"""ArduPilot's bits that this link implements: integers are C-cast like ArduPilot's (QGC's
APM plugin converts them, MAVProxy and MAVSDK assume them for ArduPilot). ArduPilot's others
(FTP, MISSION_FENCE, MISSION_RALLY, SET_POSITION_TARGET_*, COMPASS_CALIBRATION, ...) are not
claimed, since none of them is implemented here."""


def autopilot_version(info: VersionInfo) -> Message:
    """AUTOPILOT_VERSION: capabilities MAVLINK2 | MISSION_INT | COMMAND_INT | C_CAST."""
    sw = ((info.major & 0xFF) << 24 | (info.minor & 0xFF) << 16 | (info.patch & 0xFF) << 8
          | mavlink.FIRMWARE_VERSION_TYPE_DEV)
    custom = list(info.git_hash[:8].ljust(8, b"\0"))
    return mavlink.MAVLink_autopilot_version_message(
        capabilities=CAPABILITIES, flight_sw_version=sw, middleware_sw_version=0,
        os_sw_version=0, board_version=0, flight_custom_version=custom,
        middleware_custom_version=[0] * 8, os_custom_version=[0] * 8,
        vendor_id=info.vendor_id, product_id=info.product_id, uid=info.uid)


def protocol_version() -> Message:
    """PROTOCOL_VERSION: MAVLink 2 (200), 1 still understood (100), the definitions' git hash.

    QGroundControl asks for it at connect (InitialConnectStateMachine::_stateRequestProtocolVersion)
    and falls back to MAVLink 1 for the vehicle when it never comes; MAVLink 1 cannot be signed.
    """
    return mavlink.MAVLink_protocol_version_message(
        version=200, min_version=100, max_version=200,
        spec_version_hash=list(bytes.fromhex(DEFINITIONS_COMMIT)[:8]),
        library_version_hash=[0] * 8)


def available_modes(modes: Sequence[tuple[int, str]], index: int) -> list[Message]:
    """AVAILABLE_MODES for mode `index` (1-based), or every mode when index is 0."""
    chosen = range(1, len(modes) + 1) if index == 0 else [index]
    out: list[Message] = []
    for i in chosen:
        if not 1 <= i <= len(modes):
            continue
        number, name = modes[i - 1]
        out.append(mavlink.MAVLink_available_modes_message(
            number_modes=len(modes), mode_index=i,
            standard_mode=mavlink.MAV_STANDARD_MODE_NON_STANDARD, custom_mode=number,
            properties=0, mode_name=_name(name, 35)))
    return out


def home_position(lat_deg: float, lon_deg: float, alt_m: float, time_usec: int) -> Message:
    """HOME_POSITION: where the boat was when it armed (or first had a fix)."""
    return mavlink.MAVLink_home_position_message(
        latitude=_e7(lat_deg), longitude=_e7(lon_deg), altitude=_mm(alt_m), x=0.0, y=0.0,
        z=0.0, q=[1.0, 0.0, 0.0, 0.0], approach_x=0.0, approach_y=0.0, approach_z=0.0,
        time_usec=time_usec)


def snapshot(vehicle: Vehicle, now_s: float, boot_s: float,
             home: tuple[float, float, float] | None = None) -> Snapshot:
    """Sample the vehicle once for this tick's messages."""
    since_boot = max(0.0, now_s - boot_s)
    return Snapshot(telemetry=vehicle.telemetry(), armed=bool(vehicle.armed),
                    custom_mode=int(vehicle.custom_mode),
                    time_boot_ms=int(since_boot * 1000.0), time_usec=int(since_boot * 1e6),
                    home=home)


# --- scheduling ------------------------------------------------------------------------


def rate_hz(ch_overrides: dict[int, float], stream: Stream, params: ParamStore) -> float:
    """The rate a channel sends `stream` at: its override, else the parameter, else fixed."""
    if stream.msg_id in ch_overrides:
        return ch_overrides[stream.msg_id]
    if stream.param is None:
        return stream.fixed_hz
    return float(params.get(stream.param))


def interval_to_hz(interval_us: float) -> float | None:
    """SET_MESSAGE_INTERVAL's param2 as a rate: -1 off, 0 default (None), else 1e6/µs."""
    if interval_us == -1:
        return 0.0
    if interval_us == 0:
        return None
    return min(MAX_RATE_HZ, 1e6 / interval_us)


def _next_grid(now: float, interval: float, inclusive: bool) -> float:
    """The first multiple of `interval` at or after (inclusive) or after `now`."""
    k = math.ceil(now / interval - 1e-9) if inclusive else math.floor(now / interval + 1e-9) + 1
    return k * interval


def due_streams(next_due: dict[int, float], interval_used: dict[int, float],
                overrides: dict[int, float], params: ParamStore, now: float) -> list[Stream]:
    """The streams a channel must send now; advances their next-due times."""
    out: list[Stream] = []
    for stream in STREAMS:
        hz = rate_hz(overrides, stream, params)
        if hz <= 0.0:
            next_due.pop(stream.msg_id, None)
            interval_used.pop(stream.msg_id, None)
            continue
        interval = 1.0 / min(hz, MAX_RATE_HZ)
        due = next_due.get(stream.msg_id)
        if due is None or interval_used.get(stream.msg_id) != interval:
            # New or re-rated stream: from the next point of the rate's common time grid
            # (multiples of the interval), so every channel at this rate is due in the same
            # tick and gets the same message, logged once.
            grid = _next_grid(now, interval, inclusive=True)
            due = grid if due is None else min(due, grid)
            interval_used[stream.msg_id] = interval
        if now + 1e-9 >= due:
            out.append(stream)
            due += interval
            if due <= now:  # fell behind (slow loop): do not burst to catch up
                due = _next_grid(now, interval, inclusive=False)
        next_due[stream.msg_id] = due
    return out
