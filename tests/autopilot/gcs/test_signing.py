"""MAVLink 2 signing on the ground-station link: who may command, replays, the key's secrecy."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from structlog.testing import capture_logs

from autopilot.gcs.signing import (
    TICKS_PER_S,
    Signing,
    SigningKeyError,
    load_key,
    wall_to_signing_ticks,
)
from tests.helpers.gcs import GcsClient, LinkThread, mavlink, read_tlog

KEY = bytes(range(100, 132))
WRONG_KEY = bytes(range(32))


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    """A 32-byte key file readable only by its owner."""
    path = tmp_path / "signing.key"
    path.write_bytes(KEY)
    os.chmod(path, 0o600)
    return path


@pytest.fixture
def server(tmp_path: Path, key_file: Path) -> Iterator[LinkThread]:
    """A signing link with a tlog, listening on two UDP ports."""
    with LinkThread(endpoints=["udpin:127.0.0.1:0", "udpin:127.0.0.1:0"],
                    signing_key_path=key_file, tlog_path=tmp_path / "run.tlog") as s:
        yield s


def _arm_packet(client: GcsClient, arm: int = 1) -> bytes:
    """A packed (and, if the client signs, signed) COMMAND_LONG arm/disarm."""
    msg = client.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, arm,
                                         0, 0, 0, 0, 0, 0)
    buf = bytes(msg.pack(client.mav))
    client.mav.seq = (client.mav.seq + 1) % 256
    return buf


def _ack(client: GcsClient) -> int:
    return int(client.wait("COMMAND_ACK", cond=lambda m: m.command == 400).result)


def test_unsigned_arm_is_refused_and_a_signed_one_accepted(server: LinkThread) -> None:
    """Without the key the arm is DENIED and nothing moves; with it, ACCEPTED."""
    plain = GcsClient(server.port)
    signed = GcsClient(server.port, sysid=250, key=KEY)
    try:
        plain.heartbeat()
        hb = plain.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1)
        assert hb.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED
        assert plain.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            mavlink.MAV_RESULT_DENIED
        assert not server.vehicle.armed
        assert signed.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            mavlink.MAV_RESULT_ACCEPTED
        assert server.vehicle.armed
        assert server.call(lambda: server.link.signing.refused["unsigned"]) >= 1
    finally:
        plain.close()
        signed.close()


def test_telemetry_is_signed_and_verifies_with_the_key(server: LinkThread) -> None:
    """A client holding the key accepts the vehicle's packets as validly signed."""
    signed = GcsClient(server.port, key=KEY)
    try:
        signed.conn.mav.signing.allow_unsigned_callback = None  # accept only valid signatures
        signed.heartbeat()
        hb = signed.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1)
        assert hb._signed
        assert signed.wait("GLOBAL_POSITION_INT")._signed
    finally:
        signed.close()


def test_a_badly_signed_command_is_refused(server: LinkThread) -> None:
    """A command signed with the wrong key is DENIED."""
    wrong = GcsClient(server.port, key=WRONG_KEY)
    try:
        assert wrong.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            mavlink.MAV_RESULT_DENIED
        assert not server.vehicle.armed
        refused = server.call(lambda: dict(server.link.signing.refused))
        assert refused.get("bad signature or replayed timestamp", 0) >= 1
    finally:
        wrong.close()


def test_a_replayed_signed_command_is_refused_on_any_link(server: LinkThread) -> None:
    """A recorded signed arm works once; played back (same or other port) it is DENIED."""
    port_b = server.link.local_address(1)
    assert port_b is not None
    signed = GcsClient(server.port, key=KEY)
    attacker = GcsClient(port_b[1])
    try:
        recorded = _arm_packet(signed, 1)
        signed.conn.write(recorded)
        assert _ack(signed) == mavlink.MAV_RESULT_ACCEPTED
        signed.conn.write(_arm_packet(signed, 0))
        assert _ack(signed) == mavlink.MAV_RESULT_ACCEPTED and not server.vehicle.armed
        signed.conn.write(recorded)
        assert _ack(signed) == mavlink.MAV_RESULT_DENIED
        attacker.conn.write(recorded)
        assert _ack(attacker) == mavlink.MAV_RESULT_DENIED
        assert not server.vehicle.armed
    finally:
        signed.close()
        attacker.close()


def test_a_forged_future_timestamp_does_not_lock_out_the_gcs(server: LinkThread) -> None:
    """A wrong-key packet claiming a far-future timestamp does not advance the replay table."""
    signed = GcsClient(server.port, key=KEY, link_id=3)
    forger = GcsClient(server.port, key=WRONG_KEY, link_id=3)
    try:
        forger.mav.signing.timestamp = signed.mav.signing.timestamp + 3600 * TICKS_PER_S
        forger.conn.write(_arm_packet(forger, 1))
        assert _ack(forger) == mavlink.MAV_RESULT_DENIED
        signed.conn.write(_arm_packet(signed, 1))
        assert _ack(signed) == mavlink.MAV_RESULT_ACCEPTED
    finally:
        signed.close()
        forger.close()


def test_unsigned_writes_are_refused_but_reads_allowed(server: LinkThread) -> None:
    """Unsigned PARAM_SET echoes the old value, mission writes are DENIED, reads still work."""
    plain = GcsClient(server.port)
    try:
        plain.mav.param_set_send(1, 1, b"TRK_D1", 650.0, mavlink.MAV_PARAM_TYPE_REAL32)
        echo = plain.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D1")
        assert echo.param_value == pytest.approx(500.0)
        assert server.params.get("TRK_D1") == pytest.approx(500.0)
        plain.mav.mission_clear_all_send(1, 1, 0)
        assert plain.wait("MISSION_ACK").type == mavlink.MAV_MISSION_DENIED
        plain.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
        ack = plain.wait("COMMAND_ACK", cond=lambda m: m.command == 11)
        assert ack.result == mavlink.MAV_RESULT_DENIED and server.vehicle.custom_mode == 4
        plain.mav.param_request_read_send(1, 1, b"TRK_D2", -1)
        assert plain.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D2")
        plain.mav.mission_request_list_send(1, 1, 0)
        assert plain.wait("MISSION_COUNT").count == 0
    finally:
        plain.close()


def test_only_signed_heartbeats_count_as_a_ground_station(server: LinkThread) -> None:
    """An unsigned GCS heartbeat gets telemetry but does not feed the GCS failsafe."""
    plain = GcsClient(server.port, sysid=200)
    signed = GcsClient(server.port, sysid=201, key=KEY)
    try:
        plain.heartbeat()
        plain.wait("HEARTBEAT")
        signed.heartbeat()
        signed.wait("HEARTBEAT")
        signed.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        seen = server.call(lambda: {s for s, _ in server.vehicle.gcs_heartbeats})
        assert seen == {201}
        assert server.call(lambda: server.link.active_gcs) == 201
    finally:
        plain.close()
        signed.close()


def test_the_key_never_reaches_the_tlog_or_the_logs(
        tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Neither the tlog nor any log line holds the key; SETUP_SIGNING is refused and stripped."""
    tlog = tmp_path / "keyless.tlog"
    offered = bytes(range(200, 232))
    with capture_logs() as events, LinkThread(signing_key_path=key_file, tlog_path=tlog) as s:
        signed = GcsClient(s.port, key=KEY)
        signed.heartbeat()
        signed.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        signed.mav.setup_signing_send(1, 1, list(offered), 0)
        text = signed.wait("STATUSTEXT")
        assert "SETUP_SIGNING refused" in text.text
        signed.close()
    data = tlog.read_bytes()
    types = {m.get_type() for m in read_tlog(tlog)}
    assert {"HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "STATUSTEXT"} <= types
    assert "SETUP_SIGNING" not in types
    for secret in (KEY, offered):
        assert secret not in data
    logged = repr(events) + capsys.readouterr().out
    for secret in (KEY, offered):
        assert secret.hex() not in logged and repr(secret) not in logged
        assert str(list(secret)) not in logged


def test_signing_timestamp_is_persisted_and_never_goes_back(tmp_path: Path, key_file: Path) -> None:
    """At shutdown the timestamp is saved; a restart with the clock set back continues from it."""
    stamp_file = tmp_path / "signing.key.timestamp"
    now = time.time()
    with LinkThread(signing_key_path=key_file, wall_clock=lambda: now) as s:
        c = GcsClient(s.port)
        c.heartbeat()
        c.wait("HEARTBEAT")
        c.close()
    saved = int(json.loads(stamp_file.read_text())["timestamp"])
    assert saved >= wall_to_signing_ticks(now)
    back = Signing(key_file, wall_clock=lambda: now - 86_400.0)
    assert back.timestamp >= saved


def test_key_file_formats(tmp_path: Path) -> None:
    """A key loads from 32 raw bytes or 64 hex digits; anything else is refused by name only."""
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexed = tmp_path / "hex.key"
    hexed.write_text(KEY.hex() + "\n")
    assert load_key(raw) == KEY == load_key(hexed)
    bad = tmp_path / "bad.key"
    bad.write_text("correct horse battery staple")
    with pytest.raises(SigningKeyError) as err:
        load_key(bad)
    assert "horse" not in str(err.value) and str(bad) in str(err.value)
