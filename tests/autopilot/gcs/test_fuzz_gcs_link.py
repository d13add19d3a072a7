"""Hostile MAVLink on the live ground-station link: it keeps running and nothing absurd gets in.

A real `GcsLink` (signing off, so every message reaches its handler) serves a `FakeVehicle`
on 127.0.0.1 UDP; a mavutil ground station that made itself the active GCS sends random
datagrams: random bytes, truncated or bit-flipped frames, and well-formed frames of every
message the link acts on with absurd field values (PARAM_SET NaN/inf/3e38, commands with
NaN parameters, MANUAL_CONTROL at ±32767, GLOBAL_POSITION_INT at the int32 limits, FOLLOW_TARGET
full of NaN). After each batch a read-only request must still be answered, every parameter
must be finite and in range, and the vehicle must have been handed only finite values; at
the end heartbeats still flow and the tlog still reads back.

tests/autopilot/gcs/test_link.py::test_junk_datagrams_do_not_become_ground_stations covers one junk
datagram; the driver decoders' own fuzz lives in tests/drivers/.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.gcs.vehicle import MODE_HOLD, TargetReport
from autopilot.params import PARAMS
from drivers.mavlink_target import observation_from_report
from drivers.messages import TargetObservation
from tests.helpers.fake_vehicle import FakeVehicle
from tests.helpers.fuzz import budget
from tests.helpers.gcs import GcsClient, LinkThread, mavlink, read_tlog

PROBE = b"SR_AIS"

u8 = st.integers(0, 255)
u16 = st.integers(0, 0xFFFF)
i16 = st.integers(-32768, 32767) | st.sampled_from([-32768, -1000, 0, 1000, 32767])
i32 = st.integers(-(2**31), 2**31 - 1) | st.sampled_from([-(2**31), 2**31 - 1, 0, 900_000_000])
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
f32 = st.floats(width=32) | st.sampled_from(
    [math.nan, math.inf, -math.inf, 3.0e38, -3.0e38, 1.0e38, 0.0, -0.0, 1e-45, 21196.0])
target_sys = st.sampled_from([1, 0]) | u8
target_comp = st.sampled_from([1, 0]) | u8
param_ids = st.sampled_from([s.name.encode() for s in PARAMS]) | st.binary(max_size=16)
commands = st.sampled_from([
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_DO_FOLLOW,
    mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION,
]) | u16
floats3 = st.lists(f32, min_size=3, max_size=3)


def _enc(name: str, *fields: st.SearchStrategy[Any]) -> st.SearchStrategy[tuple[str, tuple]]:
    return st.tuples(st.just(name), st.tuples(*fields))


MESSAGES = st.one_of(
    _enc("param_set", target_sys, target_comp, param_ids, f32, st.integers(0, 11)),
    _enc("param_request_read", target_sys, target_comp, param_ids, i16),
    _enc("param_request_list", target_sys, target_comp),
    _enc("command_long", target_sys, target_comp, commands, u8, f32, f32, f32, f32, f32, f32, f32),
    _enc("command_int", target_sys, target_comp, u8, commands, u8, u8, f32, f32, f32, f32, i32,
         i32, f32),
    _enc("set_mode", target_sys, u8, u32 | st.sampled_from([0, 4, 6, 10])),
    _enc("manual_control", target_sys, i16, i16, i16, i16, u16),
    _enc("global_position_int", u32, i32, i32, i32, i32, i16, i16, i16, u16),
    _enc("follow_target", u64, u8, i32, i32, f32, floats3, floats3,
         st.lists(f32, min_size=4, max_size=4), floats3, floats3, u64),
    _enc("heartbeat", u8, u8, u8, u32, u8),
    _enc("mission_count", target_sys, target_comp, u16, u8),
    _enc("mission_clear_all", target_sys, target_comp, u8),
    _enc("mission_request_list", target_sys, target_comp, u8),
    _enc("mission_request_int", target_sys, target_comp, u16, u8),
    _enc("mission_item_int", target_sys, target_comp, u16, u8, u16, u8, u8, f32, f32, f32, f32,
         i32, i32, f32, u8),
    _enc("mission_set_current", target_sys, target_comp, u16),
    _enc("file_transfer_protocol", u8, target_sys, target_comp,
         st.lists(u8, min_size=251, max_size=251)),
    _enc("setup_signing", target_sys, target_comp, st.lists(u8, min_size=32, max_size=32), u64),
)


def _pack(client: GcsClient, name: str, args: tuple) -> bytes:
    msg = getattr(client.mav, f"{name}_encode")(*args)
    buf = bytes(msg.pack(client.mav))
    client.mav.seq = (client.mav.seq + 1) % 256
    return buf


Item = tuple[str, Any]
ITEMS: st.SearchStrategy[Item] = st.one_of(
    st.tuples(st.just("bytes"), st.binary(max_size=300)),
    st.tuples(st.just("frame"), MESSAGES),
    st.tuples(st.just("truncated"), st.tuples(MESSAGES, st.integers(1, 300))),
    st.tuples(st.just("flipped"), st.tuples(MESSAGES, st.integers(0, 300), st.integers(1, 255))),
)


def _bytes_of(client: GcsClient, item: Item) -> bytes:
    kind, what = item
    if kind == "bytes":
        return bytes(what)
    if kind == "frame":
        return _pack(client, *what)
    if kind == "truncated":
        (name, args), cut = what
        buf = _pack(client, name, args)
        return buf[: cut % len(buf)]
    (name, args), at, mask = what
    buf = bytearray(_pack(client, name, args))
    buf[at % len(buf)] ^= mask
    return bytes(buf)


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LinkThread, GcsClient, Path]]:
    """One link for the whole module (hypothesis runs many examples against it), its tlog."""
    tlog = tmp_path_factory.mktemp("gcs-fuzz") / "fuzz.tlog"
    with LinkThread(tlog_path=tlog) as server:
        gcs = GcsClient(server.port)
        gcs.heartbeat()
        gcs.wait("HEARTBEAT")
        assert server.call(lambda: server.link.active_gcs) == 255
        yield server, gcs, tlog
        gcs.close()


def _reset(server: LinkThread) -> None:
    """Back to a known state before each example (examples must not depend on each other)."""
    def run() -> None:
        for _ in range(2):  # two passes: a cross-parameter rule may block the first
            for spec in PARAMS:
                server.params.set(spec.name, server.params.default(spec.name))
        v: FakeVehicle = server.vehicle
        v.armed, v.custom_mode, v.follow_sysid, v.speed_limit_mps = False, MODE_HOLD, 0, math.inf
        for lst in (v.arm_requests, v.mode_requests, v.manual_inputs, v.target_reports):
            lst.clear()
        server.link.set_follow_override(None)
        server.link.active_gcs = 255

    server.call(run)


FLUSH = bytes(300)
"""Zeros complete any frame a fuzzed header left open (its CRC fails) and are then skipped."""


def _answered(client: GcsClient) -> bool:
    """A read-only request is answered (after a flush; retried in case one is swallowed)."""
    client.conn.write(FLUSH)
    for _ in range(10):
        client.mav.param_request_read_send(1, 1, PROBE, -1)
        try:
            client.wait("PARAM_VALUE", timeout=0.5, cond=lambda m: m.param_id == PROBE.decode())
            return True
        except AssertionError:
            continue
    return False


REPORT_FLOATS = ("lat_deg", "lon_deg", "alt_m", "vel_n_mps", "vel_e_mps", "vel_d_mps",
                 "heading_rad")


def _infinities(report: TargetReport) -> list[str]:
    return [f for f in REPORT_FLOATS if math.isinf(getattr(report, f))]


def check_invariants(server: LinkThread) -> None:
    """Parameters in range, the vehicle handed only finite values, no handler crashed."""
    state = server.call(lambda: {
        "params": server.params.snapshot(),
        "manual": list(server.vehicle.manual_inputs),
        "targets": list(server.vehicle.target_reports),
        "modes": list(server.vehicle.mode_requests),
        "follow": server.vehicle.follow_sysid,
        "speed": server.vehicle.speed_limit_mps,
        "stats": dict(server.link.stats),
        "known_modes": [n for n, _ in server.vehicle.modes()],
    })
    for spec in PARAMS:
        value = state["params"][spec.name]
        assert math.isfinite(value) and spec.min <= value <= spec.max, (spec.name, value)
        assert isinstance(value, int) == (spec.kind == "int"), (spec.name, value)
    p = state["params"]
    assert p["TRK_D2"] < p["TRK_D1"] and p["MPC_NC"] <= p["MPC_NP"]
    for sample in state["manual"]:  # axes in [-1, 1], as the Vehicle protocol promises
        assert all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in sample[:4]), sample
    for report in state["targets"]:
        assert math.isfinite(report.lat_deg) and math.isfinite(report.lon_deg), report
        assert not _infinities(report), report  # NaN is "not sent"; infinity never
        # What the daemon makes of it (VehicleCore.on_target_message): nothing, or a valid
        # observation.
        obs = observation_from_report(report)
        assert obs is None or isinstance(obs, TargetObservation), report
    assert all(m in state["known_modes"] for m in state["modes"]), state["modes"]
    assert 0 <= state["follow"] <= 255
    assert state["speed"] == math.inf or (math.isfinite(state["speed"]) and state["speed"] > 0)
    assert state["stats"].get("handler_errors", 0) == 0, state["stats"]
    assert state["stats"].get("stream_errors", 0) == 0, state["stats"]


@budget(ci=150, cap=8000)
@given(items=st.lists(ITEMS, min_size=1, max_size=8), together=st.booleans())
def test_property_fuzz_hostile_datagrams_keep_the_link_sane(
        live: tuple[LinkThread, GcsClient, Path], items: list[Item], together: bool) -> None:
    """Random and absurd MAVLink never stops the link, bends a parameter or reaches the boat raw."""
    server, gcs, _ = live
    _reset(server)
    chunks = [_bytes_of(gcs, item) for item in items]
    for chunk in [b"".join(chunks)] if together else chunks:
        if chunk:
            gcs.conn.write(chunk)
    assert _answered(gcs), "the link stopped answering"
    check_invariants(server)


def test_fuzz_link_still_beats_and_logs_after_the_fuzzing(
        live: tuple[LinkThread, GcsClient, Path]) -> None:
    """After the hostile traffic, heartbeats still arrive at 1 Hz and the tlog reads back."""
    _server, gcs, tlog = live
    gcs.drain(0.2)
    beats = gcs.collect("HEARTBEAT", 2.6, cond=lambda m: m.get_srcSystem() == 1)
    assert len(beats) >= 2
    assert _answered(gcs)
    messages = read_tlog(tlog)
    assert len(messages) > 100
    assert "SETUP_SIGNING" not in {m.get_type() for m in messages}


ABSURD_COMMANDS = [
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (math.nan, 0.0)),
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (math.inf, 21196.0)),
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0000001, 0.0)),
    (mavlink.MAV_CMD_DO_SET_MODE, (math.nan, 6.0)),
    (mavlink.MAV_CMD_DO_SET_MODE, (1.0, math.nan)),
    (mavlink.MAV_CMD_DO_SET_MODE, (1.0, 6.5)),
    (mavlink.MAV_CMD_DO_SET_MODE, (1.0, 3.0e38)),
    (mavlink.MAV_CMD_DO_FOLLOW, (math.nan,)),
    (mavlink.MAV_CMD_DO_FOLLOW, (256.0,)),
    (mavlink.MAV_CMD_DO_FOLLOW, (-1.0,)),
    (mavlink.MAV_CMD_DO_FOLLOW, (math.inf,)),
    (mavlink.MAV_CMD_DO_CHANGE_SPEED, (1.0, math.nan)),
    (mavlink.MAV_CMD_DO_CHANGE_SPEED, (1.0, math.inf)),
    (mavlink.MAV_CMD_DO_CHANGE_SPEED, (1.0, -math.inf)),
    (mavlink.MAV_CMD_DO_CHANGE_SPEED, (1.0, -5.0)),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (math.nan, 1000.0)),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (30.0, math.nan)),
    (mavlink.MAV_CMD_REQUEST_MESSAGE, (math.nan,)),
]


def test_fuzz_absurd_command_parameters_are_refused(
        live: tuple[LinkThread, GcsClient, Path]) -> None:
    """NaN, infinite or out-of-range command parameters are DENIED and change nothing."""
    server, gcs, _ = live
    for command, params in ABSURD_COMMANDS:
        _reset(server)
        ack = gcs.command(command, *params)
        assert ack.result in (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_FAILED), (
            command, params, ack.result)
        state = server.call(lambda: (server.vehicle.armed, server.vehicle.custom_mode,
                                     server.vehicle.follow_sysid, server.vehicle.speed_limit_mps,
                                     list(server.vehicle.arm_requests)))
        assert state == (False, MODE_HOLD, 0, math.inf, []), (command, params, state)


ABSURD_FLOATS = [math.nan, math.inf, -math.inf, 3.0e38, -3.0e38, 1.0e38]
OWN_TYPE = {"float": mavlink.MAV_PARAM_TYPE_REAL32, "int": mavlink.MAV_PARAM_TYPE_INT32}


def _set_every_parameter(server: LinkThread, gcs: GcsClient, value: float,
                         types: dict[str, list[int]]) -> dict[str, tuple[float, float]]:
    """PARAM_SET `value` for every parameter with each type in types[kind]; what changed."""
    _reset(server)
    before = server.call(lambda: server.params.snapshot())
    for spec in PARAMS:
        for ptype in types[spec.kind]:
            gcs.mav.param_set_send(1, 1, spec.name.encode(), value, ptype)
            gcs.wait("PARAM_VALUE", cond=lambda m, n=spec.name: m.param_id == n)
    after = server.call(lambda: server.params.snapshot())
    check_invariants(server)
    return {k: (before[k], after[k]) for k in before if before[k] != after[k]}


@pytest.mark.parametrize("value", ABSURD_FLOATS)
def test_fuzz_absurd_parameter_values_are_refused_for_every_parameter(
        live: tuple[LinkThread, GcsClient, Path], value: float) -> None:
    """PARAM_SET NaN/inf/±3e38 (REAL32 for floats, bytewise INT32 for ints) changes nothing."""
    server, gcs, _ = live
    types = {"float": [OWN_TYPE["float"]], "int": [OWN_TYPE["int"]]}
    # A NaN's or an infinity's bit pattern read bytewise is an integer far outside every range.
    assert _set_every_parameter(server, gcs, value, types) == {}


@pytest.mark.parametrize("value", [math.nan, 2.0])
def test_fuzz_bug_parameter_set_with_a_foreign_type_is_reinterpreted(
        live: tuple[LinkThread, GcsClient, Path], value: float) -> None:
    """A PARAM_SET whose param_type is not the parameter's own type changes nothing."""
    server, gcs, _ = live
    small = [mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT16]
    types = {"float": small, "int": small}
    assert _set_every_parameter(server, gcs, value, types) == {}


def test_fuzz_target_reports_at_the_int32_limits_stay_finite(
        live: tuple[LinkThread, GcsClient, Path]) -> None:
    """GLOBAL_POSITION_INT at lat ±214° and FOLLOW_TARGET full of NaN reach the boat finite."""
    server, gcs, _ = live
    _reset(server)
    big = 2**31 - 1
    gcs.mav.global_position_int_send(0, big, -big - 1, big, big, 32767, -32768, 32767, 65534)
    nan3 = [math.nan] * 3
    gcs.mav.follow_target_send(2**64 - 1, 0xFF, big, big, math.nan, nan3, nan3,
                               [math.nan] * 4, nan3, nan3, 0)
    gcs.mav.follow_target_send(0, 0xFF, 0, 0, math.inf, [math.inf] * 3, nan3,
                               [math.inf, 0.0, 0.0, 0.0], nan3, nan3, 0)
    assert _answered(gcs)
    reports = server.call(lambda: list(server.vehicle.target_reports))
    assert [r.source for r in reports] == ["GLOBAL_POSITION_INT", "FOLLOW_TARGET",
                                           "FOLLOW_TARGET"]
    assert reports[0].lat_deg == pytest.approx(214.7483647)  # the link does not judge; the
    assert observation_from_report(reports[0]) is None  # daemon refuses it
    check_invariants(server)


def test_fuzz_bug_follow_target_infinity_reaches_the_vehicle(
        live: tuple[LinkThread, GcsClient, Path]) -> None:
    """A FOLLOW_TARGET with infinite velocity hands the vehicle no infinity."""
    server, gcs, _ = live
    _reset(server)
    gcs.mav.follow_target_send(0, 3, int(63.4e7), int(10.4e7), math.inf, [0.0, 0.0, math.inf],
                               [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0)
    assert _answered(gcs)
    reports = server.call(lambda: list(server.vehicle.target_reports))
    assert len(reports) == 1 and not _infinities(reports[0]), reports


INT16_MAX = 32767


def test_fuzz_bug_manual_control_unused_axes_are_not_full_deflection(
        live: tuple[LinkThread, GcsClient, Path]) -> None:
    """MANUAL_CONTROL with unused (INT16_MAX) axes hands the boat no value outside [-1, 1]."""
    server, gcs, _ = live
    _reset(server)
    gcs.mav.manual_control_send(1, 200, 0, INT16_MAX, INT16_MAX, 0)
    gcs.mav.manual_control_send(1, INT16_MAX, 100, 0, 0, 0)
    gcs.mav.manual_control_send(1, -32768, -32768, -32768, -32768, 0)
    assert _answered(gcs)
    samples = server.call(lambda: list(server.vehicle.manual_inputs))
    assert len(samples) == 3
    for x, y, z, r, _sysid, _t in samples:
        for axis in (x, y, z, r):
            assert math.isnan(axis) or -1.0 <= axis <= 1.0, samples
