"""The ground-station link end to end: a mavutil ground station over UDP on 127.0.0.1."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from pathlib import Path

import pytest

from autopilot.gcs.vehicle import MODE_FOLLOW, MODE_HOLD
from autopilot.params import ParamStore
from tests.helpers.fake_vehicle import FakeVehicle
from tests.helpers.gcs import GcsClient, LinkThread, mavlink, read_tlog
from tests.helpers.paths import free_udp_port


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LinkThread]:
    """A link with a FakeVehicle, listening on an ephemeral UDP port, logging a tlog."""
    with LinkThread(tlog_path=tmp_path / "run.tlog") as s:
        yield s


@pytest.fixture
def gcs(server: LinkThread) -> Iterator[GcsClient]:
    """A mavutil ground station that has introduced itself with a heartbeat."""
    client = GcsClient(server.port)
    client.heartbeat()
    client.wait("HEARTBEAT")
    yield client
    client.close()


def _int_param(msg: object) -> int:
    """A PARAM_VALUE's integer value, C-cast as ArduPilot sends it (12 as 12.0)."""
    value = msg.param_value  # type: ignore[attr-defined]
    assert value == int(value), value
    return int(value)


def test_heartbeat_identifies_a_surface_boat(gcs: GcsClient) -> None:
    """The heartbeat says boat, ArduPilot (Rover's personality), custom mode HOLD, disarmed."""
    hb = gcs.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1)
    assert hb.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
    assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == MODE_HOLD
    assert gcs.conn.flightmode == "HOLD"


def test_parameter_download_is_complete_and_indexed(server: LinkThread, gcs: GcsClient) -> None:
    """PARAM_REQUEST_LIST to MAV_COMP_ID_ALL returns every parameter once, count and index right."""
    gcs.mav.param_request_list_send(1, mavlink.MAV_COMP_ID_ALL)
    n = len(server.params)
    got = {}
    for _ in range(n):
        m = gcs.wait("PARAM_VALUE")
        got[m.param_index] = m
    assert sorted(got) == list(range(n))
    assert all(m.param_count == n for m in got.values())
    for spec in server.params:
        assert got[server.params.index(spec.name)].param_id == spec.name
    np_msg = got[server.params.index("MPC_NP")]
    assert np_msg.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert _int_param(np_msg) == 10


def test_parameter_read_by_name_and_by_index(server: LinkThread, gcs: GcsClient) -> None:
    """PARAM_REQUEST_READ answers by name (index -1) and by index."""
    gcs.mav.param_request_read_send(1, 1, b"TRK_D2", -1)
    m = gcs.wait("PARAM_VALUE")
    assert m.param_id == "TRK_D2" and m.param_value == pytest.approx(300.0)
    index = server.params.index("GUI_TAU_S")
    gcs.mav.param_request_read_send(1, 1, b"", index)
    m = gcs.wait("PARAM_VALUE")
    assert m.param_id == "GUI_TAU_S" and m.param_index == index


def test_parameter_set_echoes_the_new_value(server: LinkThread, gcs: GcsClient) -> None:
    """A valid PARAM_SET changes the store and is echoed with PARAM_VALUE."""
    gcs.mav.param_set_send(1, 1, b"TRK_D1", 650.0, mavlink.MAV_PARAM_TYPE_REAL32)
    m = gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D1")
    assert m.param_value == pytest.approx(650.0)
    assert server.call(lambda: server.params.get("TRK_D1")) == pytest.approx(650.0)


def test_integer_parameter_set_is_c_cast_like_ardupilot(
        server: LinkThread, gcs: GcsClient) -> None:
    """An INT32 set as 12.0 is applied and echoed as 12.0; a REAL32 11.9999 or 12.7 sets 12."""
    gcs.mav.param_set_send(1, 1, b"MPC_NP", 12.0, mavlink.MAV_PARAM_TYPE_INT32)
    m = gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_NP")
    assert m.param_type == mavlink.MAV_PARAM_TYPE_INT32 and m.param_value == 12.0
    assert server.call(lambda: server.params.get("MPC_NP")) == 12
    for sent, applied in ((13.9999, 14), (12.7, 12)):
        gcs.mav.param_set_send(1, 1, b"MPC_NP", sent, mavlink.MAV_PARAM_TYPE_REAL32)
        m = gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_NP")
        assert m.param_type == mavlink.MAV_PARAM_TYPE_INT32 and m.param_value == applied
        assert server.call(lambda: server.params.get("MPC_NP")) == applied


def test_refused_parameter_set_echoes_the_old_value_and_says_why(
        server: LinkThread, gcs: GcsClient) -> None:
    """An out-of-range set leaves the value, echoes it, and a STATUSTEXT gives the rule."""
    gcs.mav.param_set_send(1, 1, b"TRK_D1", -5.0, mavlink.MAV_PARAM_TYPE_REAL32)
    text = gcs.wait("STATUSTEXT")
    m = gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D1")
    assert m.param_value == pytest.approx(500.0)
    assert "TRK_D1" in text.text and "outside" in text.text
    gcs.mav.param_set_send(1, 1, b"TRK_D2", 600.0, mavlink.MAV_PARAM_TYPE_REAL32)
    text = gcs.wait("STATUSTEXT")
    assert "TRK_D2 must be less than TRK_D1" in text.text
    m = gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D2")
    assert m.param_value == pytest.approx(300.0)


def test_arming_is_refused_without_a_fix_then_accepted(server: LinkThread, gcs: GcsClient) -> None:
    """No fix: FAILED and a PreArm STATUSTEXT; with a fix: ACCEPTED and the armed bit."""
    server.vehicle.has_fix = False
    ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    assert ack.target_system == 255 and ack.target_component == 190
    text = gcs.wait("STATUSTEXT")
    assert text.text.startswith("PreArm:") and "fix" in text.text
    assert text.severity == mavlink.MAV_SEVERITY_CRITICAL
    server.vehicle.has_fix = True
    ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    hb = gcs.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1
                  and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and not server.vehicle.armed


def test_mode_changes_by_command_and_by_set_mode(server: LinkThread, gcs: GcsClient) -> None:
    """FOLLOW and back to HOLD with MAV_CMD_DO_SET_MODE, then with the SET_MODE message."""
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, custom, MODE_FOLLOW)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    gcs.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1 and m.custom_mode == MODE_FOLLOW)
    assert gcs.conn.flightmode == "FOLLOW"
    ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, custom, MODE_HOLD)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    gcs.mav.set_mode_send(1, custom, MODE_FOLLOW)
    ack = gcs.wait("COMMAND_ACK", cond=lambda m: m.command == mavlink.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    cur = gcs.wait("CURRENT_MODE", cond=lambda m: m.custom_mode == MODE_FOLLOW)
    assert cur.intended_custom_mode == MODE_FOLLOW
    gcs.mav.set_mode_send(1, custom, MODE_HOLD)
    gcs.wait("COMMAND_ACK", cond=lambda m: m.command == mavlink.MAVLINK_MSG_ID_SET_MODE)
    gcs.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1 and m.custom_mode == MODE_HOLD)
    assert server.vehicle.mode_requests == [MODE_FOLLOW, MODE_HOLD, MODE_FOLLOW, MODE_HOLD]


def test_mode_refusals_are_explained(server: LinkThread, gcs: GcsClient) -> None:
    """An unknown mode is DENIED; a mode the vehicle refuses is FAILED with its reason."""
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, custom, 99)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert "unknown mode 99" in gcs.wait("STATUSTEXT").text
    server.vehicle.mode_refusals[MODE_FOLLOW] = "no target"
    ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, custom, MODE_FOLLOW)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    assert gcs.wait("STATUSTEXT").text == "Mode change to FOLLOW failed: no target"
    ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 0, MODE_FOLLOW)
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_available_modes_name_every_mode(gcs: GcsClient) -> None:
    """REQUEST_MESSAGE(AVAILABLE_MODES, 0) is acked, then one message per mode follows."""
    ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    modes = [gcs.wait("AVAILABLE_MODES") for _ in range(3)]
    assert {(m.custom_mode, m.mode_name) for m in modes} == {
        (0, "MANUAL"), (4, "HOLD"), (6, "FOLLOW")}
    assert {m.mode_index for m in modes} == {1, 2, 3}
    assert all(m.number_modes == 3 for m in modes)


def test_autopilot_version_follows_its_ack(gcs: GcsClient) -> None:
    """AUTOPILOT_VERSION comes right after the ACCEPTED ack, with exactly the four capabilities."""
    gcs.drain()
    gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                              mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    ack = gcs.wait("COMMAND_ACK")
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    nxt = gcs.wait(["AUTOPILOT_VERSION", "HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GPS_RAW_INT",
                    "GPS2_RAW", "GLOBAL_POSITION_INT", "VFR_HUD", "SERVO_OUTPUT_RAW",
                    "NAV_CONTROLLER_OUTPUT", "NAMED_VALUE_FLOAT", "ADSB_VEHICLE",
                    "CURRENT_MODE"], timeout=1.0)
    assert nxt.get_type() == "AUTOPILOT_VERSION"
    assert nxt.capabilities == (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)


def test_unknown_commands_are_unsupported_at_once(gcs: GcsClient) -> None:
    """Commands the boat does not implement get MAV_RESULT_UNSUPPORTED, long or int."""
    ack = gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    ack = gcs.command(mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 1)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    gcs.mav.command_int_send(1, 1, 0, mavlink.MAV_CMD_DO_REPOSITION, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = gcs.wait("COMMAND_ACK", cond=lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 12345)
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_command_int_arms_like_command_long(server: LinkThread, gcs: GcsClient) -> None:
    """COMPONENT_ARM_DISARM as COMMAND_INT is executed and acknowledged."""
    gcs.mav.command_int_send(1, 1, 0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0,
                             1, 0, 0, 0, 0, 0, 0)
    ack = gcs.wait("COMMAND_ACK", cond=lambda m: m.command == 400)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and server.vehicle.armed


def test_message_interval_changes_the_rate(server: LinkThread, gcs: GcsClient) -> None:
    """SET_MESSAGE_INTERVAL 10 Hz raises ATTITUDE's rate; -1 stops it; GET reports it."""
    ack = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE,
                      100_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    gcs.drain(0.3)
    fast = gcs.collect("ATTITUDE", 2.0)
    assert 12 <= len(fast) <= 30  # 10 Hz for 2 s, loosely
    gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                              mavlink.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0)
    interval = gcs.wait("MESSAGE_INTERVAL")
    assert interval.message_id == mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert interval.interval_us == 100_000
    ack = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    gcs.drain(0.3)
    assert len(gcs.collect("ATTITUDE", 1.0)) <= 1
    ack = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 100_000)
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_stream_rate_parameter_sets_the_default(server: LinkThread, gcs: GcsClient) -> None:
    """Setting SR_VFR_HUD to 0 stops VFR_HUD; back to 5 Hz it flows at about 5 Hz."""
    gcs.mav.param_set_send(1, 1, b"SR_VFR_HUD", 0.0, mavlink.MAV_PARAM_TYPE_REAL32)
    gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == "SR_VFR_HUD")
    gcs.drain(0.3)
    assert len(gcs.collect("VFR_HUD", 1.0)) <= 1
    gcs.mav.param_set_send(1, 1, b"SR_VFR_HUD", 5.0, mavlink.MAV_PARAM_TYPE_REAL32)
    gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == "SR_VFR_HUD")
    assert 5 <= len(gcs.collect("VFR_HUD", 2.0)) <= 16


def test_statustext_reaches_the_ground_station_in_chunks(
        server: LinkThread, gcs: GcsClient) -> None:
    """send_statustext arrives; a 120-character text arrives as three chunks sharing an id."""
    server.call(lambda: server.link.send_statustext(mavlink.MAV_SEVERITY_INFO, "Mode FOLLOW"))
    m = gcs.wait("STATUSTEXT")
    assert (m.text, m.severity, m.id) == ("Mode FOLLOW", mavlink.MAV_SEVERITY_INFO, 0)
    long_text = "".join(chr(ord("a") + i % 26) for i in range(120))
    server.call(lambda: server.link.send_statustext(mavlink.MAV_SEVERITY_WARNING, long_text))
    chunks = [gcs.wait("STATUSTEXT") for _ in range(3)]
    assert len({c.id for c in chunks}) == 1 and chunks[0].id != 0
    assert [c.chunk_seq for c in chunks] == [0, 1, 2]
    assert "".join(c.text for c in chunks) == long_text


def test_telemetry_streams_carry_the_vehicle_state(gcs: GcsClient) -> None:
    """Position, both receivers with RTK fixed, health bits, the target and named values flow."""
    pos = gcs.wait("GLOBAL_POSITION_INT", cond=lambda m: m.get_srcSystem() == 1)
    assert pos.lat == pytest.approx(63.44e7, abs=2) and pos.lon == pytest.approx(10.40e7, abs=2)
    assert pos.hdg == round(math.degrees(0.01) * 100)
    assert gcs.wait("GPS_RAW_INT").fix_type == mavlink.GPS_FIX_TYPE_RTK_FIXED
    gps2 = gcs.wait("GPS2_RAW")
    assert gps2.fix_type == mavlink.GPS_FIX_TYPE_RTK_FIXED and gps2.satellites_visible == 17
    st = gcs.wait("SYS_STATUS")
    gps_bit = mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert st.onboard_control_sensors_present & gps_bit
    assert st.onboard_control_sensors_health & gps_bit
    assert st.voltage_battery == 12400
    nav = gcs.wait("NAV_CONTROLLER_OUTPUT")
    assert nav.wp_dist == 400 and nav.target_bearing == 0
    names = {m.name: m.value for m in gcs.collect("NAMED_VALUE_FLOAT", 1.5)}
    assert {"RANGE_M", "D_OPT_M", "RNG_ERR_M", "SOLVE_MS", "N_SP_RPS", "RUD_DEG"} <= set(names)
    assert names["RANGE_M"] == pytest.approx(400.0)
    servo = gcs.wait("SERVO_OUTPUT_RAW")
    assert 1500 < servo.servo1_raw < 1600 and 1700 < servo.servo3_raw < 1800


def test_target_is_shown_as_an_adsb_vehicle(gcs: GcsClient) -> None:
    """The tracked target appears as ADSB_VEHICLE with its id, name, position and velocity."""
    adsb = gcs.wait("ADSB_VEHICLE")
    assert adsb.ICAO_address == 42 and adsb.callsign == "TARGET"
    assert adsb.lat == pytest.approx((63.44 + 400 / 111_320) * 1e7, abs=2)
    assert adsb.hor_velocity == 500
    assert adsb.flags & mavlink.ADSB_FLAGS_VALID_COORDS


def test_target_is_shown_as_an_ais_vessel_when_enabled(gcs: GcsClient) -> None:
    """With AIS_VESSEL's rate set the target also arrives as an AIS vessel."""
    ack = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_AIS_VESSEL,
                      500_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    ais = gcs.wait("AIS_VESSEL")
    assert ais.MMSI == 42 and ais.name == "TARGET" and ais.velocity == 500


def test_missions_are_empty_and_uploads_refused(gcs: GcsClient) -> None:
    """MISSION_COUNT 0 per mission type; an upload is UNSUPPORTED; clearing is ACCEPTED."""
    for mission_type in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                         mavlink.MAV_MISSION_TYPE_RALLY):
        gcs.mav.mission_request_list_send(1, 1, mission_type)
        count = gcs.wait("MISSION_COUNT")
        assert count.count == 0 and count.mission_type == mission_type
        assert count.target_system == 255
    gcs.mav.mission_count_send(1, 1, 3, mavlink.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_UNSUPPORTED
    gcs.mav.mission_clear_all_send(1, 1, mavlink.MAV_MISSION_TYPE_FENCE)
    ack = gcs.wait("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert ack.mission_type == mavlink.MAV_MISSION_TYPE_FENCE


def test_follow_and_speed_commands_reach_the_vehicle(server: LinkThread, gcs: GcsClient) -> None:
    """DO_FOLLOW sets the followed id; DO_CHANGE_SPEED sets the limit (-2: back to SPD_MAX)."""
    assert gcs.command(mavlink.MAV_CMD_DO_FOLLOW, 7).result == mavlink.MAV_RESULT_ACCEPTED
    assert server.vehicle.follow_sysid == 7
    ack = gcs.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 2.5, -1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert server.vehicle.speed_limit_mps == pytest.approx(2.5)
    gcs.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, -2, -1)
    assert server.vehicle.speed_limit_mps == pytest.approx(15.0)
    assert gcs.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, -7).result == mavlink.MAV_RESULT_DENIED


def test_target_reports_follow_foll_sysid_semantics(server: LinkThread, gcs: GcsClient) -> None:
    """FOLL_SYSID 0 locks on the first system seen; others are ignored; a fixed id wins."""
    a = GcsClient(server.port, sysid=20, compid=1)
    b = GcsClient(server.port, sysid=21, compid=1)
    try:
        a.mav.global_position_int_send(1000, int(63.45e7), int(10.41e7), 2000, 0, 150, -50, 0,
                                       9000)
        b.mav.global_position_int_send(1000, int(63.46e7), int(10.42e7), 2000, 0, 0, 0, 0, 0)
        gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        reports = server.call(lambda: list(server.vehicle.target_reports))
        assert [r.system_id for r in reports] == [20]
        r = reports[0]
        assert r.source == "GLOBAL_POSITION_INT" and r.lat_deg == pytest.approx(63.45)
        assert (r.vel_n_mps, r.vel_e_mps) == pytest.approx((1.5, -0.5))
        assert r.heading_rad == pytest.approx(math.pi / 2)
        server.call(lambda: server.params.set("FOLL_SYSID", 21))
        b.mav.follow_target_send(5000, 1 | 2, int(63.47e7), int(10.43e7), 3.0, [1.0, 2.0, 0.0],
                                 [0.0] * 3, [1.0, 0, 0, 0], [0.0] * 3, [0.0] * 3, 0)
        a.mav.global_position_int_send(2000, int(63.45e7), int(10.41e7), 2000, 0, 0, 0, 0, 0)
        gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        reports = server.call(lambda: list(server.vehicle.target_reports))
        assert [r.system_id for r in reports] == [20, 21]
        assert reports[1].source == "FOLLOW_TARGET" and reports[1].vel_e_mps == 2.0
        assert math.isnan(reports[1].heading_rad)
    finally:
        a.close()
        b.close()


def test_manual_control_only_from_the_active_gcs(server: LinkThread, gcs: GcsClient) -> None:
    """The first GCS heard is active; another GCS's sticks are ignored until it commands."""
    other = GcsClient(server.port, sysid=254, compid=190)
    try:
        other.heartbeat()
        other.wait("HEARTBEAT")
        other.mav.manual_control_send(1, 500, 0, 0, -250, 0)
        gcs.mav.manual_control_send(1, 1000, 0, 500, 100, 0)
        gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        inputs = server.call(lambda: list(server.vehicle.manual_inputs))
        assert [(i[0], i[2], i[3], i[4]) for i in inputs] == [(1.0, 0.5, 0.1, 255)]
        assert other.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        other.mav.manual_control_send(1, 500, 0, 0, -250, 0)
        other.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        inputs = server.call(lambda: list(server.vehicle.manual_inputs))
        assert inputs[-1][4] == 254 and inputs[-1][0] == 0.5
        assert {s for s, _ in server.vehicle.gcs_heartbeats} == {254, 255}
    finally:
        other.close()


def test_several_ground_stations_each_get_streams_and_their_own_replies(
        server: LinkThread, gcs: GcsClient) -> None:
    """Two GCS on one udpin port both get heartbeats; an ack goes only to the sender."""
    other = GcsClient(server.port, sysid=254)
    try:
        other.heartbeat()
        assert other.wait("HEARTBEAT").type == mavlink.MAV_TYPE_SURFACE_BOAT
        gcs.drain()
        other.command(mavlink.MAV_CMD_NAV_LAND)
        acks = gcs.collect("COMMAND_ACK", 0.5)
        assert not acks
        assert gcs.wait("HEARTBEAT").get_srcSystem() == 1
    finally:
        other.close()


def test_udpout_endpoint_sends_to_a_listening_gcs(tmp_path: Path) -> None:
    """With `udpout:` the link streams to a GCS that listens and answers its commands."""
    port = free_udp_port()
    from pymavlink import mavutil

    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                          dialect="development")
    try:
        with LinkThread(endpoints=[f"udpout:127.0.0.1:{port}"]):
            hb = listener.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            assert hb is not None and hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
            listener.mav.command_long_send(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0,
                                           0)
            ack = listener.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    finally:
        listener.close()


def test_tcp_listen_endpoint_serves_a_client() -> None:
    """With `tcpin:` a TCP ground station gets heartbeats and parameters."""
    from pymavlink import mavutil

    with LinkThread(endpoints=["tcpin:127.0.0.1:0"]) as s:
        client = mavutil.mavlink_connection(f"tcp:127.0.0.1:{s.port}", source_system=255,
                                            dialect="development")
        try:
            assert client.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
            client.mav.param_request_read_send(1, 1, b"FOLL_SYSID", -1)
            m = client.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert m is not None and m.param_id == "FOLL_SYSID"
        finally:
            client.close()


def test_tlog_reads_back_with_what_was_sent(tmp_path: Path) -> None:
    """The .tlog opens with mavutil and holds the heartbeats, the command and its ack."""
    path = tmp_path / "run.tlog"
    with LinkThread(tlog_path=path) as s:
        client = GcsClient(s.port)
        client.heartbeat()
        client.wait("HEARTBEAT")
        client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        client.wait("GLOBAL_POSITION_INT")
        client.close()
    msgs = read_tlog(path)
    types = {m.get_type() for m in msgs}
    assert {"HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "GLOBAL_POSITION_INT",
            "SYS_STATUS"} <= types
    assert any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255 for m in msgs)
    assert any(m.get_type() == "COMMAND_ACK" and m.command == 400 and m.result == 0 for m in msgs)
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps) and stamps[0] > 1.6e9


def test_ftp_requests_are_nakked_so_tools_fall_back(gcs: GcsClient) -> None:
    """A MAVLink FTP request gets a NAK (opcode 129) at once."""
    payload = [0] * 251
    payload[3] = 4  # OpenFileRO
    gcs.mav.file_transfer_protocol_send(0, 1, 1, payload)
    reply = gcs.wait("FILE_TRANSFER_PROTOCOL")
    assert reply.payload[3] == 129 and reply.payload[5] == 4 and reply.payload[0] == 1


def test_home_position_is_served(server: LinkThread, gcs: GcsClient) -> None:
    """REQUEST_MESSAGE(HOME_POSITION) returns where the boat first had a fix."""
    ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    home = gcs.wait("HOME_POSITION")
    assert home.latitude == pytest.approx(63.44e7, abs=2)


def test_params_persist_across_links(tmp_path: Path) -> None:
    """A value set over MAVLink is in the file and loaded by the next run's store."""
    path = tmp_path / "config.params.json"
    with LinkThread(params=ParamStore(path=path)) as s:
        client = GcsClient(s.port)
        client.mav.param_set_send(1, 1, b"FS_GCS_TMO", 20.0, mavlink.MAV_PARAM_TYPE_REAL32)
        client.wait("PARAM_VALUE", cond=lambda m: m.param_id == "FS_GCS_TMO")
        client.close()
    assert ParamStore(path=path).get("FS_GCS_TMO") == pytest.approx(20.0)


def test_vehicle_announcements_go_to_every_gcs(server: LinkThread) -> None:
    """A failsafe STATUSTEXT from the daemon reaches two ground stations."""
    a, b = GcsClient(server.port, sysid=250), GcsClient(server.port, sysid=251)
    try:
        for c in (a, b):
            c.heartbeat()
            c.wait("HEARTBEAT")
        server.call(lambda: server.link.send_statustext(mavlink.MAV_SEVERITY_CRITICAL,
                                                        "GNSS Failsafe"))
        assert a.wait("STATUSTEXT").text == "GNSS Failsafe"
        assert b.wait("STATUSTEXT").text == "GNSS Failsafe"
    finally:
        a.close()
        b.close()


def test_fake_vehicle_satisfies_the_protocol() -> None:
    """FakeVehicle is a Vehicle (runtime-checkable protocol)."""
    from autopilot.gcs.vehicle import Vehicle

    assert isinstance(FakeVehicle(), Vehicle)


def test_junk_datagrams_do_not_become_ground_stations(server: LinkThread) -> None:
    """A datagram that holds no MAVLink makes no channel, so nothing is streamed to it."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(1.0)
        s.sendto(b"\x00hello, not mavlink", ("127.0.0.1", server.port))
        with pytest.raises(TimeoutError):
            s.recvfrom(1024)
    assert server.call(lambda: len(server.link.channels)) == 0


def test_tlog_has_one_record_per_message_with_three_ground_stations(tmp_path: Path) -> None:
    """Three stations each get every stream and broadcast; the tlog records each message once."""
    path = tmp_path / "run.tlog"
    with LinkThread(tlog_path=path) as s:
        clients = [GcsClient(s.port, sysid=250 + i) for i in range(3)]
        for c in clients:
            c.heartbeat()
        for c in clients:
            c.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1)
        s.call(lambda: s.link.send_statustext(mavlink.MAV_SEVERITY_INFO, "Three of you"))
        clients[0].mav.param_set_send(1, 1, b"TRK_D1", 480.0, mavlink.MAV_PARAM_TYPE_REAL32)
        for c in clients:  # the text and the new value are broadcast to all three
            assert c.wait("STATUSTEXT", cond=lambda m: m.text == "Three of you")
            assert c.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D1").param_value \
                == pytest.approx(480.0)
        for c in clients:
            c.drain(1.0)
        received = [c.mav.total_packets_received for c in clients]
        for c in clients:
            c.close()
    records = read_tlog(path)
    mine = [m for m in records if m.get_srcSystem() == 1]
    assert sum(m.get_type() == "STATUSTEXT" and m.text == "Three of you" for m in mine) == 1
    assert sum(m.get_type() == "PARAM_VALUE" and m.param_id == "TRK_D1" for m in mine) == 1
    assert sum(m.get_type() == "PARAM_SET" for m in records) == 1  # the one received
    # Every station received about as much as the log holds, not a third of it.
    assert min(received) > 30
    assert max(received) - 5 <= len(mine) <= max(received) + 40, (len(mine), received)
    beats = [m._timestamp for m in mine if m.get_type() == "HEARTBEAT"]
    assert len(beats) >= 3 and min(b - a for a, b in itertools.pairwise(beats)) > 0.5, beats
    assert sum(m.get_type() == "HEARTBEAT" and m.get_srcSystem() >= 250 for m in records) == 3
