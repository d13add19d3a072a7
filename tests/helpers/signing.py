"""The boat's signing key for tests, and signed packets and acks built by a GcsClient."""

from __future__ import annotations

import hashlib
from typing import Any

from tests.helpers.gcs import GcsClient, mavlink

KEY = hashlib.sha256(b"test_security_signing: the boat's key").digest()


def _ack(client: GcsClient, command: int) -> int:
    return int(client.wait("COMMAND_ACK", cond=lambda m: m.command == command).result)


def _signed_packet(client: GcsClient, msg: Any, timestamp: int) -> bytes:
    """`msg` packed and signed by `client` as if at signing `timestamp` (10 µs ticks)."""
    client.mav.signing.timestamp = timestamp
    buf = bytes(msg.pack(client.mav))
    client.mav.seq = (client.mav.seq + 1) % 256
    return buf


def _arm_msg(client: GcsClient, arm: int) -> Any:
    return client.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, arm,
                                          0, 0, 0, 0, 0, 0)


def assert_replay_denied(link: Any, recorded: bytes) -> None:
    """A stranger on `link` (a LinkThread) replays a recorded signed ARM: DENIED, not armed."""
    attacker = GcsClient(link.port)
    try:
        attacker.conn.write(recorded)
        assert _ack(attacker, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_DENIED
        assert not link.vehicle.armed
    finally:
        attacker.close()
