"""The parameter table and ParamStore: declaration rules, validation, persistence, listeners."""

from __future__ import annotations

import json
import math
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import development as mavlink

from autopilot.gcs.params import decode_value, encode_value
from autopilot.params import MAX_NAME_LEN, PARAMS, ParamError, ParamSpec, ParamStore, atomic_write

BRIEF_NAMES = {
    "MPC_Q1", "MPC_R1", "MPC_Q2", "MPC_R2", "MPC_NP", "MPC_NC", "MPC_HU", "MPC_HPSI",
    "TRK_D1", "TRK_D2", "TRK_DT", "GUI_TAU_S", "GUI_VCLOSE", "GUI_ASTERN_K", "SPD_MAX",
    "FOLL_SYSID", "FS_GNSS_TMO", "FS_HDG_TMO", "FS_TGT_TMO", "FS_ACT_TMO", "FS_GCS_TMO",
    "FS_GCS_ACT", "FS_RESUME",
}


def test_table_declares_every_tunable_once_within_mavlink_limits() -> None:
    """Names are unique ASCII ≤ 16 chars, defaults lie in range, every brief name is there."""
    names = [p.name for p in PARAMS]
    assert len(names) == len(set(names))
    assert set(names) >= BRIEF_NAMES
    assert any(n.startswith("SR_") for n in names)
    for p in PARAMS:
        assert 1 <= len(p.name) <= MAX_NAME_LEN and p.name.isascii()
        assert p.min <= p.default <= p.max and p.description
        assert p.kind in ("int", "float")
    store = ParamStore()
    assert store.get("MPC_NP") == 10 and store.get("MPC_NC") == 1
    assert store.get("TRK_D1") == 500.0 and store.get("TRK_D2") == 300.0


def test_index_order_is_stable_and_matches_the_table() -> None:
    """Index i is the i-th declaration, by name and by position."""
    store = ParamStore()
    for i, spec in enumerate(PARAMS):
        assert store.index(spec.name) == i
        assert store.spec_at(i) is spec
    assert [s.name for s in store] == [s.name for s in PARAMS]
    with pytest.raises(IndexError):
        store.spec_at(len(PARAMS))
    with pytest.raises(KeyError):
        store.get("NOPE")


def test_set_validates_range_type_and_cross_checks() -> None:
    """Out-of-range, non-integer, non-finite and d2 ≥ d1 sets are refused with a reason."""
    store = ParamStore()
    assert store.set("TRK_D1", 800.0) == (True, "")
    ok, why = store.set("TRK_D1", 1e9)
    assert not ok and "outside" in why and "TRK_D1" in why
    ok, why = store.set("MPC_NP", 2.5)
    assert not ok and "integer" in why
    ok, why = store.set("SPD_MAX", math.nan)
    assert not ok and "finite" in why
    ok, why = store.set("TRK_D2", 800.0)
    assert not ok and why == "TRK_D2 must be less than TRK_D1"
    ok, why = store.set("MPC_NC", 11)
    assert not ok and "MPC_NC must not exceed MPC_NP" in why
    ok, why = store.set("UNKNOWN", 1)
    assert not ok and "unknown" in why
    assert store.get("TRK_D2") == 300.0 and store.get("MPC_NP") == 10
    assert store.set("MPC_NP", 12.0) == (True, "") and store.get("MPC_NP") == 12
    assert isinstance(store.get("MPC_NP"), int)


def test_listeners_hear_accepted_changes_only() -> None:
    """A listener is called once per accepted change and can unsubscribe."""
    store = ParamStore()
    heard: list[tuple[str, float]] = []
    unsubscribe = store.subscribe(lambda n, v: heard.append((n, v)))
    store.set("GUI_TAU_S", 40.0)
    store.set("GUI_TAU_S", 40.0)  # no change, no call
    store.set("GUI_TAU_S", -1.0)  # refused
    unsubscribe()
    store.set("GUI_TAU_S", 50.0)
    assert heard == [("GUI_TAU_S", 40.0)]


def test_defaults_override_from_config() -> None:
    """The daemon's config values replace table defaults; a bad override names the rule."""
    store = ParamStore(defaults={"TRK_D1": 7.0, "TRK_D2": 3.0, "FS_GCS_ACT": 0})
    assert store.get("TRK_D1") == 7.0 and store.default("TRK_D2") == 3.0
    with pytest.raises(ParamError, match="TRK_D2 must be less than TRK_D1"):
        ParamStore(defaults={"TRK_D1": 7.0})
    with pytest.raises(ParamError, match="SPD_MAX"):
        ParamStore(defaults={"SPD_MAX": math.inf})
    with pytest.raises(KeyError):
        ParamStore(defaults={"NOPE": 1.0})


def test_values_persist_and_reload(tmp_path: Path) -> None:
    """An accepted set is written to the file and the next store starts from it."""
    path = tmp_path / "config.params.json"
    store = ParamStore(path=path)
    store.set("TRK_D1", 650.0)
    store.set("FOLL_SYSID", 7)
    saved = json.loads(path.read_text())["params"]
    assert saved == {"FOLL_SYSID": 7, "TRK_D1": 650.0}
    again = ParamStore(path=path)
    assert again.get("TRK_D1") == 650.0 and again.get("FOLL_SYSID") == 7
    assert again.load_problems == []


def test_bad_file_entries_are_skipped_never_fatal(tmp_path: Path) -> None:
    """Unknown names, wrong types, out-of-range and cross-rule breaks are skipped and reported."""
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"params": {
        "TRK_D1": 100.0, "TRK_D2": 200.0, "NOPE": 1, "MPC_NP": "ten", "SPD_MAX": 99.0,
        "GUI_TAU_S": 45.0}}))
    store = ParamStore(path=path)
    assert store.get("GUI_TAU_S") == 45.0
    assert store.get("TRK_D1") == 500.0 and store.get("TRK_D2") == 300.0
    assert store.get("MPC_NP") == 10 and store.get("SPD_MAX") == 15.0
    text = "\n".join(store.load_problems)
    for fragment in ("NOPE", "MPC_NP", "SPD_MAX", "TRK_D2 must be less than TRK_D1"):
        assert fragment in text
    path.write_text("{not json")
    assert ParamStore(path=path).get("TRK_D1") == 500.0
    path.write_text("[1, 2]")
    assert ParamStore(path=path).load_problems


def test_atomic_write_leaves_no_temporary_files(tmp_path: Path) -> None:
    """atomic_write replaces the file in one step and cleans up after itself."""
    target = tmp_path / "sub" / "f.json"
    atomic_write(target, b"one")
    atomic_write(target, b"two")
    assert target.read_bytes() == b"two"
    assert os.listdir(target.parent) == ["f.json"]


def test_format_table_lists_every_parameter() -> None:
    """format_table has a header and one row per parameter with its unit and range."""
    store = ParamStore()
    store.set("TRK_D1", 650.0)
    lines = store.format_table().splitlines()
    assert lines[0].split()[:5] == ["name", "value", "default", "unit", "range"]
    assert len(lines) == len(PARAMS) + 1
    row = next(line for line in lines if line.startswith("TRK_D1 "))
    assert "650" in row and "500" in row and " m " in row and "1..20000" in row


def test_a_malformed_table_is_rejected() -> None:
    """A name over 16 characters or a duplicate is a ParamError at construction."""
    long_name = ParamSpec("A_NAME_LONGER_THAN_16", "float", "", 0, 1, 0, "x")
    with pytest.raises(ParamError):
        ParamStore(specs=(long_name,))
    dup = ParamSpec("X", "float", "", 0, 1, 0, "x")
    with pytest.raises(ParamError):
        ParamStore(specs=(dup, dup))


@given(st.integers(min_value=-(2**24), max_value=2**24))
def test_integer_values_roundtrip_c_cast(value: int) -> None:
    """Every integer a float32 holds exactly travels as that float and reads back (C cast)."""
    as_float, ptype = encode_value("int", value)
    assert ptype == mavlink.MAV_PARAM_TYPE_INT32 and as_float == float(value)
    as_float32 = struct.unpack("<f", struct.pack("<f", as_float))[0]
    assert decode_value("int", as_float32) == value


@given(st.floats(min_value=-(2**23), max_value=2**23, width=32))
@example(131072.984375)  # 0.0156 below an integer where a float32's step is 0.0156: rounds up
def test_float_sets_on_integers_truncate_after_ardupilots_rounding_addition(x: float) -> None:
    """A float set on an integer is x + 0.01 away from zero, truncated (AP_Param::set_float).

    ArduPilot adds in float32, so the sum itself rounds to the float32 grid: a value rounds
    up to the next integer only within 0.01 plus half a float32 step of it (the step is
    2**-6 at 2**17, where 131072.984375 + 0.01 is the float32 131073.0)."""
    got = decode_value("int", x)
    assert isinstance(got, int) and abs(got - x) < 1.0
    half_step = float(np.spacing(np.float32(abs(x)))) / 2.0
    # only a near-integer rounds up
    assert got == math.trunc(x) or abs(x - round(x)) <= 0.01 + half_step
    assert decode_value("int", float(round(x))) == round(x)


def test_integer_parameter_ranges_are_exact_in_a_float32() -> None:
    """Every integer parameter's range is inside ±2**24, so the C cast is exact."""
    for p in PARAMS:
        if p.kind == "int":
            assert -(2**24) <= p.min <= p.max <= 2**24


@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_float_values_roundtrip_as_real32(value: float) -> None:
    """A float32 value is sent and read back unchanged as REAL32."""
    as_float, ptype = encode_value("float", value)
    assert ptype == mavlink.MAV_PARAM_TYPE_REAL32 and decode_value("float", as_float) == value


def test_controller_tunables_reach_bompc() -> None:
    """MPC_R1_TRAV, MPC_R2_TRAV and MPC_REG_TRAV (D20, D22) set the controller's fields."""
    from autopilot.config import parse_config
    from autopilot.vehicle import VehicleCore
    from mpc.vessel import load_vessel

    store = ParamStore()
    core = VehicleCore(parse_config(""), load_vessel("dtmb5415"), store)
    base = core._bompc_params()
    assert (base.r1_travel, base.r2_travel, base.regime_travel_weight) == (0.0, 0.09, 0.03)
    for name, value in (("MPC_R1_TRAV", 0.2), ("MPC_R2_TRAV", 0.5), ("MPC_REG_TRAV", 1.0)):
        assert store.set(name, value)[0]
    got = core._bompc_params()
    assert (got.r1_travel, got.r2_travel, got.regime_travel_weight) == (0.2, 0.5, 1.0)
