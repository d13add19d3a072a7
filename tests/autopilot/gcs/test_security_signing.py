"""Security of the ground-station link with signing on: who may act, replays, the key's secrecy.

tests/autopilot/gcs/test_signing.py already covers: an unsigned and a wrong-key COMMAND_LONG arm
(test_unsigned_arm_is_refused_and_a_signed_one_accepted, test_a_badly_signed_command_is_refused),
an unsigned PARAM_SET, MISSION_CLEAR_ALL and SET_MODE
(test_unsigned_writes_are_refused_but_reads_allowed), the same signed bytes replayed on the
same and on another port (test_a_replayed_signed_command_is_refused_on_any_link), a forged
far-future timestamp (test_a_forged_future_timestamp_does_not_lock_out_the_gcs), unsigned
heartbeats (test_only_signed_heartbeats_count_as_a_ground_station) and SETUP_SIGNING being
stripped from the tlog (test_the_key_never_reaches_the_tlog_or_the_logs). This file adds the
rest of the matrix and what those do not check.

Every attacker here spoofs the legitimate ground station's system/component id, so only the
signature stands between it and the boat. Each attack is followed by a read-only probe from
the attacker's own socket (PARAM_REQUEST_READ, allowed unsigned) whose answer proves the
attack datagram was processed before the vehicle's state is inspected.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import math
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import structlog

from autopilot import eventlog
from autopilot.gcs.signing import TICKS_PER_S
from autopilot.gcs.vehicle import MODE_FOLLOW, MODE_HOLD
from autopilot.params import PARAMS
from tests.helpers.gcs import GcsClient, LinkThread, mavlink, read_tlog
from tests.helpers.signing import KEY, _ack, _arm_msg, _signed_packet, assert_replay_denied

WRONG_KEY = hashlib.sha256(b"test_security_signing: an attacker's guess").digest()
OFFERED_KEY = hashlib.sha256(b"test_security_signing: a key offered by SETUP_SIGNING").digest()
GCS_SYSID, GCS_COMPID = 255, 190


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    """The key as 64 hex digits (the form docs/gcs.md tells users to make), mode 600."""
    path = tmp_path / "signing.key"
    path.write_text(KEY.hex() + "\n")
    os.chmod(path, 0o600)
    return path


@pytest.fixture
def server(tmp_path: Path, key_file: Path) -> Iterator[LinkThread]:
    """A signing link with a tlog, listening on one UDP port."""
    with LinkThread(signing_key_path=key_file, tlog_path=tmp_path / "run.tlog") as s:
        yield s


@pytest.fixture
def legit(server: LinkThread) -> Iterator[GcsClient]:
    """The real ground station: holds the key and has made itself the active GCS."""
    client = GcsClient(server.port, sysid=GCS_SYSID, compid=GCS_COMPID, key=KEY, link_id=1)
    client.heartbeat()
    client.wait("HEARTBEAT")
    client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert server.call(lambda: server.link.active_gcs) == GCS_SYSID
    yield client
    client.close()


def _attacker(server: LinkThread, kind: str) -> GcsClient:
    """A station spoofing the ground station's ids: unsigned, or signed with a wrong key."""
    key = {"unsigned": None, "wrong_key": WRONG_KEY}[kind]
    return GcsClient(server.port, sysid=GCS_SYSID, compid=GCS_COMPID, key=key, link_id=1)


def _probe(client: GcsClient, name: bytes = b"TRK_D2") -> Any:
    """A read-only request whose answer shows everything sent before it was handled."""
    client.mav.param_request_read_send(1, 1, name, -1)
    return client.wait("PARAM_VALUE", cond=lambda m: m.param_id == name.decode())


@dataclass(frozen=True)
class Attack:
    """One write a ground station can make: how to send it, the refusal, the state it changes."""

    send: Callable[[GcsClient], None]
    answer: Callable[[GcsClient], object] | None
    """Waits for the vehicle's reply to a refused attempt and returns what to compare."""
    refused_answer: object
    effect: Callable[[LinkThread], object] | None
    """The state the attempt would change, read on the link's thread (None: it has none)."""
    before: object = None


def _cmd_long(command: int, *params: float) -> Callable[[GcsClient], None]:
    p = [*params, *[0.0] * (7 - len(params))]
    return lambda c: c.mav.command_long_send(1, 1, command, 0, *p)


def _arming(s: LinkThread) -> object:
    return (s.vehicle.armed, list(s.vehicle.arm_requests))


def _mode(s: LinkThread) -> object:
    return (s.vehicle.custom_mode, list(s.vehicle.mode_requests))


ATTACKS: dict[str, Attack] = {
    "COMMAND_LONG arm": Attack(
        _cmd_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1),
        lambda c: _ack(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM), mavlink.MAV_RESULT_DENIED,
        _arming, (False, [])),
    "COMMAND_INT arm": Attack(
        lambda c: c.mav.command_int_send(1, 1, 0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0,
                                         1, 0, 0, 0, 0, 0, 0),
        lambda c: _ack(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM), mavlink.MAV_RESULT_DENIED,
        _arming, (False, [])),
    "SET_MODE": Attack(
        lambda c: c.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_FOLLOW),
        lambda c: _ack(c, mavlink.MAVLINK_MSG_ID_SET_MODE), mavlink.MAV_RESULT_DENIED,
        _mode, (MODE_HOLD, [])),
    "DO_SET_MODE": Attack(
        _cmd_long(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                  MODE_FOLLOW),
        lambda c: _ack(c, mavlink.MAV_CMD_DO_SET_MODE), mavlink.MAV_RESULT_DENIED,
        _mode, (MODE_HOLD, [])),
    "PARAM_SET": Attack(
        lambda c: c.mav.param_set_send(1, 1, b"TRK_D1", 650.0, mavlink.MAV_PARAM_TYPE_REAL32),
        lambda c: c.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D1").param_value,
        500.0, lambda s: s.params.get("TRK_D1"), 500.0),
    "MISSION_COUNT": Attack(
        lambda c: c.mav.mission_count_send(1, 1, 3, mavlink.MAV_MISSION_TYPE_MISSION),
        lambda c: c.wait("MISSION_ACK").type, mavlink.MAV_MISSION_DENIED, None),
    "MISSION_CLEAR_ALL": Attack(
        lambda c: c.mav.mission_clear_all_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION),
        lambda c: c.wait("MISSION_ACK").type, mavlink.MAV_MISSION_DENIED, None),
    "MANUAL_CONTROL": Attack(
        lambda c: c.mav.manual_control_send(1, 1000, 0, 0, 800, 0),
        None, None, lambda s: list(s.vehicle.manual_inputs), []),
    "DO_FOLLOW": Attack(
        _cmd_long(mavlink.MAV_CMD_DO_FOLLOW, 77),
        lambda c: _ack(c, mavlink.MAV_CMD_DO_FOLLOW), mavlink.MAV_RESULT_DENIED,
        lambda s: s.vehicle.follow_sysid, 0),
    "DO_CHANGE_SPEED": Attack(
        _cmd_long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 0.5, -1),
        lambda c: _ack(c, mavlink.MAV_CMD_DO_CHANGE_SPEED), mavlink.MAV_RESULT_DENIED,
        lambda s: s.vehicle.speed_limit_mps, math.inf),
    "GLOBAL_POSITION_INT as the target": Attack(
        lambda c: c.mav.global_position_int_send(1000, int(63.45e7), int(10.41e7), 0, 0, 100,
                                                 0, 0, 0),
        None, None, lambda s: list(s.vehicle.target_reports), []),
}

ALREADY_COVERED = {
    ("unsigned", "COMMAND_LONG arm"),  # test_unsigned_arm_is_refused_and_a_signed_one_accepted
    ("wrong_key", "COMMAND_LONG arm"),  # test_a_badly_signed_command_is_refused
    ("unsigned", "SET_MODE"),  # test_unsigned_writes_are_refused_but_reads_allowed
    ("unsigned", "PARAM_SET"),  # test_unsigned_writes_are_refused_but_reads_allowed
    ("unsigned", "MISSION_CLEAR_ALL"),  # test_unsigned_writes_are_refused_but_reads_allowed
}
MATRIX = [(k, a) for k in ("unsigned", "wrong_key") for a in ATTACKS
          if (k, a) not in ALREADY_COVERED]


def _refused(server: LinkThread) -> int:
    return server.call(lambda: sum(server.link.signing.refused.values()))


@pytest.mark.parametrize(("kind", "attack"), MATRIX, ids=[f"{k}-{a}" for k, a in MATRIX])
def test_a_write_without_the_key_takes_no_effect(
        server: LinkThread, legit: GcsClient, kind: str, attack: str) -> None:
    """A station without the key, even posing as the active GCS, cannot change anything."""
    spec = ATTACKS[attack]
    if spec.effect is not None:
        assert server.call(lambda: spec.effect(server)) == spec.before  # type: ignore[misc]
    refused_before = _refused(server)
    attacker = _attacker(server, kind)
    try:
        spec.send(attacker)
        if spec.answer is not None:
            assert spec.answer(attacker) == spec.refused_answer
        _probe(attacker)
        if spec.effect is not None:
            assert server.call(lambda: spec.effect(server)) == spec.before  # type: ignore[misc]
        assert _refused(server) == refused_before + 1
        # The refused attempt did not lock the real ground station out either.
        assert legit.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                             mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
            mavlink.MAV_RESULT_ACCEPTED
        assert server.call(lambda: server.link.active_gcs) == GCS_SYSID
    finally:
        attacker.close()


@pytest.mark.parametrize("attack", [a for a, s in ATTACKS.items() if s.effect is not None])
def test_the_same_write_with_the_key_does_take_effect(
        server: LinkThread, legit: GcsClient, attack: str) -> None:
    """The signed ground station's identical request changes the state the refusal protects."""
    spec = ATTACKS[attack]
    assert spec.effect is not None
    if attack.startswith("GLOBAL_POSITION_INT"):
        sender = GcsClient(server.port, sysid=20, compid=1, key=KEY, link_id=2)
    else:
        sender = legit
    try:
        spec.send(sender)
        _probe(sender)
        assert server.call(lambda: spec.effect(server)) != spec.before  # type: ignore[misc]
    finally:
        if sender is not legit:
            sender.close()


def test_a_correctly_signed_packet_older_than_the_last_one_is_refused(
        server: LinkThread, legit: GcsClient) -> None:
    """A new packet signed with the key but stamped before the stream's last one is DENIED."""
    stream = (1, GCS_SYSID, GCS_COMPID)
    last = server.call(lambda: server.link.signing.state.stream_timestamps[stream])
    late = _signed_packet(legit, _arm_msg(legit, 1), last - TICKS_PER_S // 2)
    legit.conn.write(late)
    assert _ack(legit, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_DENIED
    assert not server.vehicle.armed
    equal = _signed_packet(legit, _arm_msg(legit, 1), last)
    legit.conn.write(equal)
    assert _ack(legit, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_DENIED
    refused = server.call(lambda: dict(server.link.signing.refused))
    assert refused.get("bad signature or replayed timestamp", 0) >= 2
    fresh = _signed_packet(legit, _arm_msg(legit, 1), last + TICKS_PER_S)
    legit.conn.write(fresh)
    assert _ack(legit, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_ACCEPTED


def test_a_new_signed_stream_more_than_a_minute_behind_is_refused(server: LinkThread) -> None:
    """A first packet from a new (link, system, component) over a minute old is DENIED."""
    vehicle_now = server.call(lambda: server.link.signing.timestamp)
    stale = GcsClient(server.port, sysid=GCS_SYSID, compid=GCS_COMPID, key=KEY, link_id=9)
    recent = GcsClient(server.port, sysid=GCS_SYSID, compid=GCS_COMPID, key=KEY, link_id=10)
    try:
        stale.conn.write(_signed_packet(stale, _arm_msg(stale, 1),
                                        vehicle_now - 120 * TICKS_PER_S))
        assert _ack(stale, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_DENIED
        assert not server.vehicle.armed
        # The spec's window: a stream that starts up to a minute behind is accepted.
        recent.conn.write(_signed_packet(recent, _arm_msg(recent, 1),
                                         vehicle_now - 30 * TICKS_PER_S))
        assert _ack(recent, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_ACCEPTED
    finally:
        stale.close()
        recent.close()


def test_a_packet_recorded_before_a_reboot_is_refused_after_it(
        tmp_path: Path, key_file: Path) -> None:
    """After a restart (replay table empty) a signed packet recorded 2 minutes earlier is DENIED."""
    import time

    now = time.time()
    with LinkThread(signing_key_path=key_file, wall_clock=lambda: now) as first:
        gcs = GcsClient(first.port, key=KEY, link_id=4)
        gcs.mav.signing.timestamp = first.call(lambda: first.link.signing.timestamp)
        recorded = _signed_packet(gcs, _arm_msg(gcs, 1), gcs.mav.signing.timestamp)
        gcs.conn.write(recorded)
        assert _ack(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_ACCEPTED
        gcs.close()
    with LinkThread(signing_key_path=key_file, wall_clock=lambda: now + 120.0) as second:
        assert_replay_denied(second, recorded)


@pytest.mark.parametrize("kind", ["unsigned", "wrong_key"])
def test_a_heartbeat_without_the_key_never_makes_a_station_active(
        server: LinkThread, kind: str) -> None:
    """Before any signed station speaks, a keyless heartbeat does not make its sender active."""
    intruder = GcsClient(server.port, sysid=77, key=None if kind == "unsigned" else WRONG_KEY)
    try:
        intruder.heartbeat()
        intruder.wait("HEARTBEAT")
        intruder.mav.manual_control_send(1, 1000, 0, 0, 800, 0)
        _probe(intruder)
        assert server.call(lambda: server.link.active_gcs) is None
        assert server.call(lambda: list(server.vehicle.gcs_heartbeats)) == []
        assert server.call(lambda: list(server.vehicle.manual_inputs)) == []
    finally:
        intruder.close()


def test_signed_manual_control_from_a_station_that_is_not_active_is_ignored(
        server: LinkThread, legit: GcsClient) -> None:
    """With signing on, a second keyed GCS's sticks are ignored while the first one is active."""
    second = GcsClient(server.port, sysid=254, compid=GCS_COMPID, key=KEY, link_id=2)
    try:
        second.heartbeat()
        second.wait("HEARTBEAT")
        second.mav.manual_control_send(1, 1000, 0, 0, 800, 0)
        _probe(second)
        assert server.call(lambda: list(server.vehicle.manual_inputs)) == []
        assert server.call(lambda: server.link.stats["manual_control_ignored"]) >= 1
        legit.mav.manual_control_send(1, 300, 0, 0, -200, 0)
        _probe(legit)
        inputs = server.call(lambda: list(server.vehicle.manual_inputs))
        assert [(i[0], i[3], i[4]) for i in inputs] == [(0.3, -0.2, GCS_SYSID)]
    finally:
        second.close()


def _out_of_range(spec: Any) -> list[tuple[float, int]]:
    """PARAM_SET (value, type) pairs that break `spec`'s range or type."""
    span = spec.max - spec.min
    real = mavlink.MAV_PARAM_TYPE_REAL32
    bad = [(math.nan, real), (math.inf, real), (-math.inf, real), (3.0e38, real),
           (-3.0e38, real)]
    if spec.kind == "int":
        for v in (int(spec.max) + 1, int(spec.min) - 1, int(spec.max) + 1000):
            bad.append((float(v), mavlink.MAV_PARAM_TYPE_INT32))  # C-cast, as ArduPilot's
        bad.append((spec.max + 1.5, real))
    else:
        bad += [(spec.max + max(1.0, span), real), (spec.min - max(1.0, span), real)]
    return bad


def test_no_parameter_can_be_set_out_of_range_even_with_the_key(
        server: LinkThread, legit: GcsClient) -> None:
    """For every parameter, NaN, ±inf, ±3e38 and out-of-range sets echo the unchanged value."""
    before = server.call(lambda: server.params.snapshot())
    for spec in PARAMS:
        for value, ptype in _out_of_range(spec):
            legit.mav.param_set_send(1, 1, spec.name.encode(), value, ptype)
            echo = legit.wait("PARAM_VALUE", cond=lambda m, n=spec.name: m.param_id == n)
            echoed: float = echo.param_value
            assert echoed == pytest.approx(before[spec.name]), (spec.name, value)
    legit.mav.param_set_send(1, 1, b"TRK_D2", 600.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert legit.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D2").param_value == \
        pytest.approx(300.0)  # TRK_D2 must stay below TRK_D1 (500)
    assert server.call(lambda: server.params.snapshot()) == before


@pytest.mark.parametrize("kind", ["unsigned", "signed"])
def test_setup_signing_over_the_link_does_not_change_the_key(
        server: LinkThread, legit: GcsClient, kind: str) -> None:
    """SETUP_SIGNING (even signed) is refused: the offered key stays useless, the old one works."""
    sender = legit if kind == "signed" else GcsClient(server.port, sysid=200)
    try:
        ts = server.call(lambda: server.link.signing.timestamp)
        sender.mav.setup_signing_send(1, 1, list(OFFERED_KEY), ts + TICKS_PER_S)
        assert "SETUP_SIGNING refused" in sender.wait(
            "STATUSTEXT", cond=lambda m: "SETUP_SIGNING" in m.text).text
    finally:
        if sender is not legit:
            sender.close()
    offered = GcsClient(server.port, sysid=GCS_SYSID, compid=GCS_COMPID, key=OFFERED_KEY,
                        link_id=5)
    try:
        assert offered.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            mavlink.MAV_RESULT_DENIED
        assert not server.vehicle.armed
    finally:
        offered.close()
    assert legit.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
        mavlink.MAV_RESULT_ACCEPTED
    assert server.call(lambda: server.link.signing.state.secret_key) == KEY


def _forms(secret: bytes) -> list[str | bytes]:
    """Ways a 32-byte key could leak into a text or binary file."""
    return [secret, secret.hex(), secret.hex().upper(), base64.b64encode(secret).decode(),
            repr(secret), str(list(secret)), secret[:16].hex(), secret[16:].hex()]


@pytest.fixture
def event_log(tmp_path: Path) -> Iterator[Path]:
    """The daemon's structlog JSON event log, configured into tmp and restored afterwards."""
    saved = structlog.get_config()
    root = logging.getLogger("autopilot")
    level, propagate = root.level, root.propagate
    log_dir = tmp_path / "logs"
    path = eventlog.configure(log_dir, level="debug", console=False)
    assert path is not None
    try:
        yield path
    finally:
        eventlog.close()
        structlog.configure(**saved)
        root.setLevel(level)
        root.propagate = propagate


def test_the_key_never_reaches_the_event_log_the_tlog_or_a_parameter(
        tmp_path: Path, key_file: Path, event_log: Path) -> None:
    """After refusals, SETUP_SIGNING and a parameter download, no form of the key is stored."""
    tlog = tmp_path / "secret.tlog"
    with LinkThread(signing_key_path=key_file, tlog_path=tlog) as s:
        legit = GcsClient(s.port, key=KEY)
        plain = GcsClient(s.port, sysid=201)
        wrong = GcsClient(s.port, sysid=202, key=WRONG_KEY)
        try:
            legit.heartbeat()
            legit.wait("HEARTBEAT")
            for c in (plain, wrong):
                assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
                    mavlink.MAV_RESULT_DENIED
            for c in (legit, plain):
                c.mav.setup_signing_send(1, 1, list(OFFERED_KEY), 0)
                c.wait("STATUSTEXT", cond=lambda m: "SETUP_SIGNING" in m.text)
            legit.mav.param_request_list_send(1, 0)
            values = [legit.wait("PARAM_VALUE") for _ in PARAMS]
            legit.mav.param_set_send(1, 1, b"TRK_D1", 650.0, mavlink.MAV_PARAM_TYPE_REAL32)
            legit.wait("PARAM_VALUE", cond=lambda m: m.param_id == "TRK_D1")
            snapshot = s.call(lambda: s.params.snapshot())
        finally:
            for c in (legit, plain, wrong):
                c.close()
    text = event_log.read_text()
    events = {json.loads(line)["event"] for line in text.splitlines()}
    assert {"signing_enabled", "gcs_refused_unsigned", "gcs_setup_signing_refused"} <= events
    data = tlog.read_bytes()
    assert "SETUP_SIGNING" not in {m.get_type() for m in read_tlog(tlog)}
    param_bytes = b"".join(struct.pack("<f", m.param_value) + m.param_id.encode()
                           for m in values)
    param_text = repr(snapshot)
    for secret in (KEY, OFFERED_KEY):
        for form in _forms(secret):
            if isinstance(form, bytes):
                assert form not in data and form not in text.encode()
            else:
                assert form not in text and form.encode() not in data
                assert form not in param_text
        for i in range(0, 29):
            assert secret[i:i + 4] not in param_bytes
