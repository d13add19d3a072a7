"""Pieces of the ground-station link without sockets: parsing, scaling, scheduling, policy."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.gcs import streams
from autopilot.gcs.link import FollowFilter, GcsLink, ftp_nak, target_report
from autopilot.gcs.params import ParamProtocol
from autopilot.gcs.signing import Signing
from autopilot.gcs.tlog import TlogWriter, packet_msg_id
from autopilot.gcs.transport import EndpointError, LinkEndpoint
from autopilot.gcs.vehicle import Telemetry
from autopilot.params import ParamStore
from tests.helpers.fake_vehicle import FakeVehicle, scene


def _codec(sysid: int = 255) -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)


def _decode(msg: mavlink.MAVLink_message, sysid: int = 255) -> mavlink.MAVLink_message:
    """Pack with a ground station's codec and decode again (fills the header)."""
    packet = msg.pack(_codec(sysid))
    out = _codec(1).parse_buffer(packet)
    assert out is not None
    return out[0]


@pytest.mark.parametrize(("text", "expected"), [
    ("udpin:0.0.0.0:14550", LinkEndpoint("udpin", "0.0.0.0", 14550)),
    ("udp:0.0.0.0:14550", LinkEndpoint("udpin", "0.0.0.0", 14550)),
    ("udpout:127.0.0.1:14551", LinkEndpoint("udpout", "127.0.0.1", 14551)),
    ("tcpin:0.0.0.0:5760", LinkEndpoint("tcpin", "0.0.0.0", 5760)),
    ("tcp:gcs.local:5760", LinkEndpoint("tcp", "gcs.local", 5760)),
    ("serial:/dev/ttyUSB0:57600", LinkEndpoint("serial", device="/dev/ttyUSB0", baud=57600)),
    ("serial:/dev/ttyAMA0", LinkEndpoint("serial", device="/dev/ttyAMA0", baud=57600)),
])
def test_endpoint_strings_parse(text: str, expected: LinkEndpoint) -> None:
    """pymavlink-style endpoint strings become LinkEndpoint values and print back."""
    ep = LinkEndpoint.parse(text)
    assert ep == expected
    assert LinkEndpoint.parse(str(ep)) == ep


@pytest.mark.parametrize("text", ["", "udpin", "udpin:14550", "ftp:host:1", "udpout:h:0",
                                  "tcp:host:port", "udpin:h:70000", "serial:",
                                  "serial:/d?baud=fast", "serial:/d:1", "memory:x"])
def test_bad_endpoint_strings_say_what_is_wrong(text: str) -> None:
    """A bad endpoint string raises EndpointError quoting it."""
    with pytest.raises(EndpointError, match="endpoint"):
        LinkEndpoint.parse(text)


def test_statustext_chunking_follows_the_spec() -> None:
    """≤ 50 bytes: one message, id 0; longer: 50-byte chunks, and an empty last chunk at 100."""
    link = GcsLink(FakeVehicle(), ParamStore(), [])
    one = link.statustext_messages(6, "x" * 50)
    assert len(one) == 1 and one[0].id == 0
    two = link.statustext_messages(6, "y" * 100)
    assert [len(m.text) for m in two] == [50, 50, 0]
    assert len({m.id for m in two}) == 1 and two[0].id != 0
    three = link.statustext_messages(6, "z" * 120)
    assert three[0].id != two[0].id and [m.chunk_seq for m in three] == [0, 1, 2]
    assert len(link.statustext_messages(9, "é" * 2000)) == 10
    assert link.statustext_messages(9, "a")[0].severity == 7


def test_follow_filter_locks_on_first_and_forgets_after_ten_seconds() -> None:
    """FOLL_SYSID 0: first sender wins, others ignored, lock released after 10 s silence."""
    f = FollowFilter()
    assert f.accept(20, 0.0, 0)
    assert not f.accept(21, 1.0, 0)
    assert f.accept(20, 9.0, 0)
    assert not f.accept(21, 18.0, 0)
    assert f.accept(21, 19.5, 0) and f.locked == 21
    assert not f.accept(21, 20.0, 30) and f.accept(30, 20.0, 30)


def test_target_report_from_follow_target_reads_heading_from_the_quaternion() -> None:
    """FOLLOW_TARGET with attitude: heading is the quaternion's yaw; without position: None."""
    yaw = math.radians(30.0)
    q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    msg = _decode(mavlink.MAVLink_follow_target_message(
        timestamp=1234, est_capabilities=1 | 8, lat=int(63.5e7), lon=int(10.5e7), alt=2.0,
        vel=[0, 0, 0], acc=[0, 0, 0], attitude_q=q, rates=[0, 0, 0], position_cov=[0, 0, 0],
        custom_state=0), sysid=9)
    report = target_report(msg, 5.0)
    assert report is not None and report.system_id == 9 and report.t_s == 5.0
    assert report.heading_rad == pytest.approx(yaw)
    assert math.isnan(report.vel_n_mps)
    no_pos = _decode(mavlink.MAVLink_follow_target_message(
        timestamp=1, est_capabilities=2, lat=0, lon=0, alt=0.0, vel=[1, 0, 0], acc=[0, 0, 0],
        attitude_q=[1, 0, 0, 0], rates=[0, 0, 0], position_cov=[0, 0, 0], custom_state=0))
    assert target_report(no_pos, 0.0) is None


def test_streams_are_scheduled_at_their_rates() -> None:
    """Over 10 s of 10 ms ticks each stream is sent rate × 10 times (±1), HEARTBEAT at 1 Hz."""
    params = ParamStore()
    next_due: dict[int, float] = {}
    used: dict[int, float] = {}
    counts: dict[int, int] = {}
    for k in range(1000):
        for s in streams.due_streams(next_due, used, {}, params, k * 0.01):
            counts[s.msg_id] = counts.get(s.msg_id, 0) + 1
    assert counts[mavlink.MAVLINK_MSG_ID_HEARTBEAT] == pytest.approx(10, abs=1)
    assert counts[mavlink.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(40, abs=1)
    assert mavlink.MAVLINK_MSG_ID_AIS_VESSEL not in counts  # SR_AIS defaults to off
    overrides = {mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0, mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.0}
    counts.clear()
    for k in range(1000, 2000):
        for s in streams.due_streams(next_due, used, overrides, params, k * 0.01):
            counts[s.msg_id] = counts.get(s.msg_id, 0) + 1
    assert counts[mavlink.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(200, abs=2)
    assert mavlink.MAVLINK_MSG_ID_VFR_HUD not in counts


def test_builders_survive_an_empty_vehicle_and_mark_unknowns() -> None:
    """With every value unknown (NaN) each builder packs; unknowns use MAVLink's markers."""
    snap = streams.Snapshot(Telemetry(), armed=False, custom_mode=4, time_boot_ms=0,
                            time_usec=0)
    codec = _codec(1)
    for stream in streams.STREAMS:
        for m in stream.build(snap):
            m.pack(codec)
    gps = streams.gps_raw_int(snap)[0]
    assert (gps.eph, gps.vel, gps.cog, gps.satellites_visible) == (65535, 65535, 65535, 255)
    assert streams.global_position_int(snap)[0].hdg == 65535
    assert streams.adsb_vehicle(snap) == [] and streams.named_value_floats(snap) == []
    assert streams.sys_status(snap)[0].voltage_battery == 65535


def test_builders_scale_si_to_mavlink_units() -> None:
    """Degrees E7, centidegrees, cm/s and millivolts come out of the SI telemetry."""
    snap = streams.Snapshot(scene(), armed=True, custom_mode=6, time_boot_ms=1500,
                            time_usec=1_500_000)
    hb = streams.heartbeat(snap)[0]
    assert hb.base_mode == (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                            | mavlink.MAV_MODE_FLAG_SAFETY_ARMED) and hb.custom_mode == 6
    pos = streams.global_position_int(snap)[0]
    assert pos.vx == round(5.1 * math.cos(0.02) * 100) and pos.alt == 500
    hud = streams.vfr_hud(snap)[0]
    assert hud.heading == 0 and hud.throttle == round(7.9 / 16 * 100)
    gps = streams.gps_raw_int(snap)[0]
    assert gps.eph == 70 and gps.h_acc == 20 and gps.yaw == round(math.degrees(0.01) * 100)
    named = {m.name: m.value for m in streams.named_value_floats(snap)}
    assert named["RUD_DEG"] == pytest.approx(1.8) and named["N_RPS"] == pytest.approx(7.9)
    modes = streams.available_modes([(0, "MANUAL"), (4, "HOLD")], 2)
    assert len(modes) == 1 and modes[0].mode_name == "HOLD" and modes[0].mode_index == 2
    assert streams.available_modes([(0, "MANUAL")], 5) == []


def test_ftp_nak_answers_the_request_header() -> None:
    """The NAK payload carries seq + 1, the session, opcode 129 and the refused opcode."""
    request = struct.pack("<HBBBBBBI", 41, 7, 4, 0, 0, 0, 0, 0)
    nak = bytes(ftp_nak(request))
    assert len(nak) == 251
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", nak)
    assert (seq, session, opcode, size, req_opcode) == (42, 7, 129, 1, 4)


def test_integer_sets_are_read_as_ardupilot_reads_them() -> None:
    """12.0 (INT32 or REAL32) sets 12; 12.7 sets 12; NaN, a bytewise 15 and UINT8 are refused."""
    store = ParamStore()
    sent: list[mavlink.MAVLink_message] = []
    texts: list[str] = []
    proto = ParamProtocol(store, 1, 1, sent.append, lambda sev, text: texts.append(text))

    def put(value: float, ptype: int = mavlink.MAV_PARAM_TYPE_INT32) -> bool:
        return proto.handle_set(mavlink.MAVLink_param_set_message(1, 1, b"MPC_NP", value, ptype))

    assert put(12.0) and store.get("MPC_NP") == 12
    assert put(13.0, mavlink.MAV_PARAM_TYPE_REAL32) and store.get("MPC_NP") == 13
    assert put(12.7) and store.get("MPC_NP") == 12
    bytewise = struct.unpack("<f", struct.pack("<i", 15))[0]
    assert not put(bytewise) and "bytewise" in texts[-1]
    assert not put(math.nan) and "not a number" in texts[-1]
    assert not put(14.0, mavlink.MAV_PARAM_TYPE_UINT8) and "INT32, not UINT8" in texts[-1]
    assert store.get("MPC_NP") == 12
    assert len(sent) == 6 and all(m.param_value == 12.0 for m in sent[2:])


def test_signing_policy_without_a_key_accepts_everything(tmp_path: Path) -> None:
    """With no key every decoded message may act."""
    s = Signing(None, wall_clock=lambda: 1.7e9)
    msg = _decode(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert not s.enabled and s.accepts(msg) == (True, "")
    s.persist()  # no-op without a key
    assert list(tmp_path.iterdir()) == []


def test_tlog_drops_setup_signing_and_junk(tmp_path: Path) -> None:
    """The tlog writer records packets but never SETUP_SIGNING nor bytes that are no packet."""
    codec = _codec()
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(codec)
    setup = mavlink.MAVLink_setup_signing_message(1, 1, list(range(32)), 0).pack(codec)
    assert packet_msg_id(setup) == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING
    with TlogWriter(tmp_path / "t.tlog", wall_clock=lambda: 1.7e9) as w:
        w.write(hb)
        w.write(setup)
        w.write(b"\x00junk")
    data = (tmp_path / "t.tlog").read_bytes()
    assert data == struct.pack(">Q", int(1.7e15)) + hb
