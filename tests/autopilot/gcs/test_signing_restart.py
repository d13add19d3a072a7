"""A restart opens no replay window: the replay table is on disk before a signed command acts.

pymavlink accepts a stream it does not know if its timestamp is at most a minute old, so a
signed ARM recorded 27 s before a restart used to be taken once more after it. The link is
real (UDP on 127.0.0.1, pymavlink ground stations); the "kill -9" case restores the file as
it was on disk the moment the ARM was acknowledged, before any shutdown could write it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from autopilot.gcs.signing import PERSIST_INTERVAL_S, Signing
from tests.helpers.gcs import GcsClient, LinkThread, mavlink
from tests.helpers.signing import KEY, _ack, _arm_msg, _signed_packet, assert_replay_denied


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(KEY.hex() + "\n")
    path.chmod(0o600)
    return path


@pytest.mark.parametrize("stop", ["clean", "kill"])
def test_arm_recorded_27_s_before_a_restart_is_refused_after_it(
        tmp_path: Path, key_file: Path, stop: str) -> None:
    """Signed ARM accepted, the daemon restarted 27 s later (cleanly, or killed right after the
    ACK): the same bytes are DENIED and the boat stays disarmed."""
    stamp_file = tmp_path / "signing.key.timestamp"
    now = time.time()
    with LinkThread(signing_key_path=key_file, wall_clock=lambda: now) as first:
        gcs = GcsClient(first.port, key=KEY, link_id=4)
        gcs.mav.signing.timestamp = first.call(lambda: first.link.signing.timestamp)
        recorded = _signed_packet(gcs, _arm_msg(gcs, 1), gcs.mav.signing.timestamp)
        gcs.conn.write(recorded)
        assert _ack(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_ACCEPTED
        on_disk_at_ack = stamp_file.read_bytes()
        gcs.close()
    if stop == "kill":
        stamp_file.write_bytes(on_disk_at_ack)  # nothing written after the ACK survives
    streams = json.loads(on_disk_at_ack)["streams"]
    assert [4, 255, 190] in [s[:3] for s in streams]
    with LinkThread(signing_key_path=key_file, wall_clock=lambda: now + 27.0) as second:
        assert_replay_denied(second, recorded)


def test_the_operator_goes_on_after_the_restart(tmp_path: Path, key_file: Path) -> None:
    """The restored table refuses only what is old: the operator's next signed ARM works."""
    now = time.time()
    with LinkThread(signing_key_path=key_file, wall_clock=lambda: now) as first:
        gcs = GcsClient(first.port, key=KEY, link_id=4)
        gcs.mav.signing.timestamp = first.call(lambda: first.link.signing.timestamp)
        gcs.conn.write(_signed_packet(gcs, _arm_msg(gcs, 1), gcs.mav.signing.timestamp))
        assert _ack(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_ACCEPTED
        last = gcs.mav.signing.timestamp
        gcs.close()
    with LinkThread(signing_key_path=key_file, wall_clock=lambda: now + 27.0) as second:
        gcs = GcsClient(second.port, key=KEY, link_id=4)
        try:
            gcs.conn.write(_signed_packet(gcs, _arm_msg(gcs, 1), last + 27 * 100_000))
            assert _ack(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == \
                mavlink.MAV_RESULT_ACCEPTED
        finally:
            gcs.close()


def test_heartbeats_are_written_once_a_second_not_each(tmp_path: Path, key_file: Path) -> None:
    """Signed read-only traffic writes the table at most once per PERSIST_INTERVAL_S."""
    from pymavlink.dialects.v20 import development as dialect

    clock = [time.time()]
    signing = Signing(key_file, wall_clock=lambda: clock[0])
    sender = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    sender.signing.secret_key = KEY
    sender.signing.sign_outgoing = True
    sender.signing.link_id = 1
    receiver = dialect.MAVLink(None)
    signing.attach(receiver)
    before = signing.persists
    for _ in range(20):  # 20 heartbeats within 0.2 s
        sender.signing.timestamp = signing.timestamp + 1
        buf = sender.heartbeat_encode(6, 8, 0, 0, 0).pack(sender)
        msg = receiver.parse_char(bytearray(buf))
        assert msg is not None and signing.accepts(msg)[0]
        clock[0] += 0.01
    assert signing.persists - before == 1
    clock[0] += PERSIST_INTERVAL_S
    sender.signing.timestamp = signing.timestamp + 1
    msg = receiver.parse_char(bytearray(sender.heartbeat_encode(6, 8, 0, 0, 0).pack(sender)))
    assert msg is not None and signing.accepts(msg)[0]
    assert signing.persists - before == 2
