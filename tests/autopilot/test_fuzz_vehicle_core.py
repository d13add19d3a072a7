"""Hostile device bytes through the real decoders into VehicleCore: setpoints stay finite and boxed.

The daemon's path without sockets: bow/stern GNSS bytes → `GnssDecoder` → `on_gnss`, target
bytes → `TargetDecoder("ais")` → `on_target_observation`, STM32 bytes → `Stm32Decoder` →
`on_actuator_feedback`, MAVLink target bytes → pymavlink → `gcs.target_report` →
`on_target_message`, and the ground station's calls (arm, modes, MANUAL_CONTROL, speed,
parameters) interleaved with control steps and setpoints. The streams mix a plausible scene
(so the boat really arms, follows and steers) with random bytes, frames carrying absurd
values, truncated and bit-flipped frames. Whatever arrives, every `ActuatorSetpoint` is
finite, inside the vessel's and config's limits, zero while disarmed, encodable for the
board, and the telemetry for the ground station still packs.

The decoders' own fuzz (never raising, counting drops) is in tests/drivers/, and
Navigator's in tests/autopilot/test_navigation.py; this file checks what comes out the other end.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from hypothesis import event, given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import development as mavlink

from autopilot.config import parse_config
from autopilot.gcs import streams as gcs_streams
from autopilot.gcs.link import target_report
from autopilot.gcs.vehicle import TargetReport
from autopilot.modes import ModeNumber
from autopilot.params import PARAMS, ParamStore
from autopilot.vehicle import VehicleCore
from drivers.ais import encode_ais_position
from drivers.gnss import GnssDecoder
from drivers.messages import ActuatorFault, ActuatorFeedback, ActuatorSetpoint, FixQuality
from drivers.nmea import encode_gga, encode_gst, encode_hdt, encode_rmc, encode_vtg
from drivers.radar import encode_ttm
from drivers.stm32 import (
    FEEDBACK,
    HEARTBEAT,
    MsgId,
    Stm32Decoder,
    encode_feedback,
    encode_frame,
    encode_setpoint,
)
from drivers.targets import TargetDecoder
from drivers.ubx import encode_nav_pvt, encode_nav_relposned
from mpc.vessel import load_vessel
from tests.helpers.fuzz import budget

CFG = parse_config("")
VESSEL = load_vessel("dtmb5415_2m")
LAT0, LON0 = 63.44, 10.40
M_PER_DEG = 111_320.0

wild = st.floats() | st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e9, -1e9,
                                      400.0, -400.0, 91.0, 181.0, 360.0, 0.0, -0.0])
"""Any float, and the absurd ones a broken or hostile device sends."""
maybe_wild = st.none() | wild
qualities = st.sampled_from(list(FixQuality))


class Rig:
    """A VehicleCore with the daemon's decoders in front of it, fed event by event."""

    def __init__(self) -> None:
        self.params = ParamStore()
        self.core = VehicleCore(CFG, VESSEL, self.params)
        self.decoders = {"bow": GnssDecoder("bow"), "stern": GnssDecoder("stern"),
                         "target": TargetDecoder(CFG.target.source), "stm32": Stm32Decoder()}
        self.mav_out = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
        self.mav_in = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav_in.robust_parsing = True
        self.t = 0.0
        self.setpoints: list[ActuatorSetpoint] = []

    def feed(self, device: str, data: bytes) -> None:
        """Bytes from one device, decoded as the daemon decodes them."""
        if device == "mavlink":
            for msg in self.mav_in.parse_buffer(data) or []:
                if msg.get_type() in ("GLOBAL_POSITION_INT", "FOLLOW_TARGET"):
                    report = target_report(msg, self.t)
                    if report is not None:
                        self.core.on_target_message(report)
            return
        for msg in self.decoders[device].feed(data, self.t):
            if device in ("bow", "stern"):
                self.core.on_gnss(msg)
            elif device == "target":
                self.core.on_target_observation(msg)
            elif isinstance(msg, ActuatorFeedback):
                self.core.on_actuator_feedback(msg)

    def scene(self) -> None:
        """One round of the clean scene, the board echoing the last setpoint."""
        last = self.setpoints[-1] if self.setpoints else None
        n, d = (last.n_rps, last.rudder_rad) if last is not None else (0.0, 0.0)
        for device, data in scene_bytes(self.t, n, d).items():
            self.feed(device, data)

    def setpoint(self) -> ActuatorSetpoint:
        """The setpoint the pump would send now, checked against the limits."""
        sp = self.core.setpoint(self.t)
        check_setpoint(self.core, sp)
        encode_setpoint(sp, len(self.setpoints) % 256)  # the board can be told it
        self.setpoints.append(sp)
        return sp


def check_setpoint(core: VehicleCore, sp: ActuatorSetpoint) -> None:
    """Finite, within [n_min, n_limit] and ±rudder_limit, and safe while disarmed."""
    assert isinstance(sp, ActuatorSetpoint)
    assert math.isfinite(sp.n_rps) and math.isfinite(sp.rudder_rad), sp
    assert VESSEL.n_min_rps - 1e-9 <= sp.n_rps <= core.n_limit_rps + 1e-9, sp
    assert abs(sp.rudder_rad) <= core.rudder_limit_rad + 1e-12, sp
    if not sp.armed:
        assert sp.n_rps == 0.0 and sp.rudder_rad == 0.0, sp


def _safe(make: Callable[[], bytes]) -> bytes:
    """An encoder's bytes, or nothing if the encoder itself refuses the values."""
    try:
        return make()
    except Exception:
        return b""


# --- a plausible scene: the boat heading north at 1 m/s, the target 60 m ahead ------------------

def scene_bytes(t: float, n_rps: float = 0.0, rudder_rad: float = 0.0) -> dict[str, bytes]:
    """One round of clean device output at time t (RTK fixes, COG heading, AIS, and the
    board's feedback echoing the last setpoint)."""
    north = 1.0 * t
    out: dict[str, bytes] = {}
    for name, offset in (("bow", 0.5), ("stern", -0.5)):
        lat = LAT0 + (north + offset) / M_PER_DEG
        out[name] = (
            encode_gga(lat_deg=lat, lon_deg=LON0, alt_m=0.5, quality=FixQuality.RTK_FIXED,
                       num_sats=17, hdop=0.7, fix_time_s=t % 86400)
            + encode_rmc(lat_deg=lat, lon_deg=LON0, sog_mps=1.0, cog_rad=0.0,
                         fix_time_s=t % 86400, quality=FixQuality.RTK_FIXED)
            + encode_hdt(heading_rad=0.0))
    out["target"] = encode_ais_position(mmsi=257000001, lat_deg=LAT0 + (north + 60) / M_PER_DEG,
                                        lon_deg=LON0, sog_mps=1.0, cog_rad=0.0, heading_rad=0.0)
    out["stm32"] = encode_feedback(ActuatorFeedback(t=t, n_rps=n_rps, rudder_rad=rudder_rad,
                                                    supply_v=12.0, faults=ActuatorFault(0)),
                                   int(t * 10) % 256)
    return out


# --- hostile frames: well-formed, absurd values ------------------------------------------------

def _gnss_frame(draw: Any) -> bytes:
    kind = draw(st.sampled_from(["gga", "rmc", "vtg", "hdt", "gst", "pvt", "relposned"]))
    if kind == "gga":
        return _safe(lambda: encode_gga(lat_deg=draw(wild), lon_deg=draw(wild), alt_m=draw(wild),
                                        quality=draw(qualities), num_sats=draw(st.integers(0, 99)),
                                        hdop=draw(maybe_wild), fix_time_s=draw(maybe_wild)))
    if kind == "rmc":
        return _safe(lambda: encode_rmc(lat_deg=draw(wild), lon_deg=draw(wild),
                                        sog_mps=draw(wild), cog_rad=draw(maybe_wild),
                                        fix_time_s=draw(maybe_wild), quality=draw(qualities)))
    if kind == "vtg":
        return _safe(lambda: encode_vtg(sog_mps=draw(wild), cog_rad=draw(maybe_wild)))
    if kind == "hdt":
        return _safe(lambda: encode_hdt(heading_rad=draw(maybe_wild)))
    if kind == "gst":
        return _safe(lambda: encode_gst(std_north_m=draw(wild), std_east_m=draw(wild),
                                        std_alt_m=draw(wild), fix_time_s=draw(maybe_wild)))
    if kind == "pvt":
        return _safe(lambda: encode_nav_pvt(
            lat_deg=draw(wild), lon_deg=draw(wild), alt_m=draw(wild), quality=draw(qualities),
            num_sats=draw(st.integers(0, 255)), vel_n_mps=draw(wild), vel_e_mps=draw(wild)))
    return _safe(lambda: encode_nav_relposned(heading_rad=draw(maybe_wild),
                                              baseline_m=draw(wild), quality=draw(qualities)))


def _target_frame(draw: Any) -> bytes:
    if draw(st.booleans()):
        return _safe(lambda: encode_ais_position(
            mmsi=draw(st.integers(0, 999_999_999)), lat_deg=draw(maybe_wild),
            lon_deg=draw(maybe_wild), sog_mps=draw(maybe_wild), cog_rad=draw(maybe_wild),
            heading_rad=draw(maybe_wild), msg_type=draw(st.sampled_from([1, 2, 3, 18, 19]))))
    return _safe(lambda: encode_ttm(target_number=draw(st.integers(0, 99)), range_m=draw(wild),
                                    bearing_rad=draw(wild), sog_mps=draw(maybe_wild),
                                    cog_rad=draw(maybe_wild)))


def _board_frame(draw: Any) -> bytes:
    layout = draw(st.sampled_from([(MsgId.FEEDBACK, FEEDBACK.size), (MsgId.HEARTBEAT,
                                                                      HEARTBEAT.size)]))
    payload = draw(st.binary(min_size=layout[1], max_size=layout[1] + 4))
    return encode_frame(layout[0], draw(st.integers(0, 255)), payload)


f32 = st.floats(width=32) | st.sampled_from([math.nan, math.inf, -math.inf, 3e38, -3e38])


def _mavlink_frame(draw: Any, mav: Any) -> bytes:
    i32 = st.integers(-(2**31), 2**31 - 1)
    i16 = st.integers(-32768, 32767)
    if draw(st.booleans()):
        msg = mav.global_position_int_encode(
            draw(st.integers(0, 2**32 - 1)), draw(i32), draw(i32), draw(i32), draw(i32),
            draw(i16), draw(i16), draw(i16), draw(st.integers(0, 65535)))
    else:
        v3 = st.lists(f32, min_size=3, max_size=3)
        msg = mav.follow_target_encode(
            draw(st.integers(0, 2**64 - 1)), draw(st.integers(0, 255)), draw(i32), draw(i32),
            draw(f32), draw(v3), draw(v3), draw(st.lists(f32, min_size=4, max_size=4)),
            draw(v3), draw(v3), 0)
    return bytes(msg.pack(mav))


@st.composite
def hostile_frame(draw: Any, device: str, mav: Any = None) -> bytes:
    """A frame for `device` with absurd values, then maybe truncated or bit-flipped."""
    frame = {"bow": _gnss_frame, "stern": _gnss_frame, "target": _target_frame,
             "stm32": _board_frame}.get(device)
    data = frame(draw) if frame else _mavlink_frame(draw, mav)
    how = draw(st.sampled_from(["as is", "as is", "truncated", "flipped"]))
    if data and how == "truncated":
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif data and how == "flipped":
        buf = bytearray(data)
        buf[draw(st.integers(0, len(buf) - 1))] ^= draw(st.integers(1, 255))
        data = bytes(buf)
    return data


DEVICES = ["bow", "stern", "target", "stm32", "mavlink"]
PARAM_NAMES = [s.name for s in PARAMS]
MODES = [int(m) for m in ModeNumber]


@st.composite
def events(draw: Any, mav: Any) -> list[tuple[str, Any]]:
    """A script: scene rounds, hostile bytes, GCS calls, control steps and setpoints."""
    script: list[tuple[str, Any]] = [("scene", None)] * draw(st.integers(0, 3))
    script += [("arm", True), ("mode", int(ModeNumber.FOLLOW))] if draw(st.booleans()) else []
    for _ in range(draw(st.integers(1, 25))):
        kind = draw(st.sampled_from(["scene", "scene", "junk", "frame", "frame", "step",
                                     "setpoint", "manual", "arm", "mode", "param", "speed",
                                     "report", "wait"]))
        if kind == "junk":
            script.append((kind, (draw(st.sampled_from(DEVICES)), draw(st.binary(max_size=200)))))
        elif kind == "frame":
            device = draw(st.sampled_from(DEVICES))
            script.append((kind, (device, draw(hostile_frame(device, mav)))))
        elif kind == "manual":
            script.append((kind, tuple(draw(wild | st.floats(-40, 40)) for _ in range(4))))
        elif kind == "arm":
            script.append((kind, draw(st.booleans())))
        elif kind == "mode":
            script.append((kind, draw(st.sampled_from(MODES) | st.integers(-5, 300))))
        elif kind == "param":
            script.append((kind, (draw(st.sampled_from(PARAM_NAMES)),
                                  draw(wild | st.integers(-5, 300) | st.floats(0, 100)))))
        elif kind == "speed":
            script.append((kind, draw(wild)))
        elif kind == "report":
            script.append((kind, tuple(draw(wild) for _ in range(7))))
        elif kind == "wait":
            script.append((kind, draw(st.floats(0.0, 30.0))))
        else:
            script.append((kind, None))
    return script


def run(rig: Rig, script: list[tuple[str, Any]]) -> None:
    """Play a script against the rig, checking every setpoint on the way."""
    core = rig.core
    for kind, arg in script:
        rig.t += 0.1
        if kind == "scene":
            rig.scene()
        elif kind in ("junk", "frame"):
            rig.feed(*arg)
        elif kind == "step":
            core.control_step(rig.t)
        elif kind == "setpoint":
            rig.setpoint()
        elif kind == "manual":
            core.manual_control(*arg, 255, rig.t)
        elif kind == "arm":
            core.request_arm(arg, force=True)
        elif kind == "mode":
            core.request_mode(arg)
        elif kind == "param":
            core.params.set(*arg)
        elif kind == "speed":
            core.set_speed_limit(arg)
        elif kind == "report":
            lat, lon, alt, vn, ve, vd, hdg = arg
            core.on_target_message(TargetReport(rig.t, 42, 1, "FOLLOW_TARGET", lat, lon, alt,
                                                vn, ve, vd, hdg, 0))
        elif kind == "wait":
            rig.t += arg
        if kind in ("step", "manual", "mode"):
            rig.setpoint()
    core.control_step(rig.t)
    rig.setpoint()


def check_telemetry(rig: Rig) -> None:
    """The ground-station telemetry built from whatever state the core reached still packs."""
    snap = gcs_streams.snapshot(rig.core, rig.t, 0.0)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for stream in gcs_streams.STREAMS:
        for msg in stream.build(snap):
            msg.pack(mav)


@budget(ci=150, cap=2500)
@given(st.data())
def test_property_fuzz_device_streams_never_give_a_bad_setpoint(data: st.DataObject) -> None:
    """Whatever the GNSS, target, board and MAVLink bytes say, the actuators get sane setpoints."""
    rig = Rig()
    run(rig, data.draw(events(rig.mav_out), label="script"))
    check_telemetry(rig)
    event(f"ended in {rig.core.mode.name}, armed={rig.core.armed}")
    event(f"propeller commanded: {any(sp.n_rps != 0.0 for sp in rig.setpoints)}")


@budget(ci=30, cap=800)
@given(st.lists(st.tuples(st.sampled_from(DEVICES[:4]), st.binary(min_size=1, max_size=120)),
                min_size=1, max_size=30))
def test_property_fuzz_random_bytes_while_following(chunks: list[tuple[str, bytes]]) -> None:
    """Armed and following on a clean scene, random bytes interleaved never upset a setpoint."""
    rig = Rig()
    for _ in range(5):
        rig.t += 0.2
        rig.scene()
    assert rig.core.request_arm(True, force=True)[0]
    assert rig.core.request_mode(int(ModeNumber.FOLLOW)) == (True, ""), \
        rig.core.nav.solution(rig.t).status
    for device, data in chunks:
        rig.t += 0.2
        rig.scene()
        rig.feed(device, data)
        rig.core.control_step(rig.t)
        rig.setpoint()
    check_telemetry(rig)


def test_fuzz_the_scene_really_follows() -> None:
    """The clean scene arms, enters FOLLOW and commands the propeller (the fuzz is not idle)."""
    rig = Rig()
    run(rig, [("scene", None)] * 5 + [("arm", True), ("mode", int(ModeNumber.FOLLOW))]
        + [("scene", None), ("step", None), ("setpoint", None), ("setpoint", None)] * 20)
    assert rig.core.mode.number is ModeNumber.FOLLOW
    assert rig.core.armed
    assert any(sp.n_rps > 0.0 for sp in rig.setpoints), rig.setpoints


def test_fuzz_manual_extremes_are_clamped_to_the_limits() -> None:
    """MANUAL_CONTROL values far outside [-1, 1] (e.g. 32.767 from INT16_MAX) stay inside limits."""
    rig = Rig()
    rig.core.request_arm(True, force=True)
    assert rig.core.request_mode(int(ModeNumber.MANUAL))[0]
    for x, r in ((32.767, 32.767), (-32.768, -32.768), (1e308, -1e308), (math.nan, 1.0)):
        rig.core.manual_control(x, 0.0, 0.0, r, 255, rig.t)
        for _ in range(40):
            rig.t += 0.5
            rig.core.manual_control(x, 0.0, 0.0, r, 255, rig.t)
            rig.core.control_step(rig.t)
            rig.setpoint()
    assert max(sp.n_rps for sp in rig.setpoints) == rig.core.n_limit_rps
    assert max(sp.rudder_rad for sp in rig.setpoints) == rig.core.rudder_limit_rad
