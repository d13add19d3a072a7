"""Hostile vessel and scenario files: a mutated shipped file loads cleanly or says which key.

tests/mpc/test_ship_vessel.py and tests/sitl/test_scenario_files.py check hand-picked bad files;
here every shipped vessel and scenario is mutated at random (a key dropped; a value replaced by
a string, NaN, ±inf, a negative, a huge number, a bool, a list or a table; an unknown key
added), written to a temporary file and loaded with `load_vessel` / `load_scenario`. The
result is either a loaded object holding no NaN or infinity, or the loader's own error:
one line, naming the mutated key (or the key a cross-key rule ties it to). Never a traceback.

The `test_fuzz_bug_*` tests at the end pin the exact inputs of bugs these tests found
(fixed since); they stay as regression tests.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import event, given
from hypothesis import strategies as st

from mpc.vessel import VESSEL_DIR, Vessel, VesselFileError, list_vessels, load_vessel
from sitl.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario
from tests.helpers.fuzz import (
    NOT_FINITE,
    Mutation,
    budget,
    get,
    mutations,
    non_finite_floats,
    one_line,
)
from tests.helpers.paths import REPO

VESSEL_DOCS = {n: tomllib.loads((VESSEL_DIR / f"{n}.toml").read_text()) for n in list_vessels()}
SCENARIO_DIR = REPO / "sitl" / "scenarios"
SCENARIO_DOCS = {n: tomllib.loads((SCENARIO_DIR / f"{n}.toml").read_text())
                 for n in builtin_scenarios()}
NOT_A_NUMBER = ("string", "empty string", "line break", "bool", "list", "table")


def _case(docs: dict[str, Any]) -> st.SearchStrategy[tuple[str, Mutation]]:
    """A shipped file's name and one mutation of it."""
    return st.sampled_from(sorted(docs)).flatmap(
        lambda n: st.tuples(st.just(n), mutations(docs[n])))


def _wild(path: str) -> str:
    """A rendered path with list indices wildcarded: target.legs[2].kind → target.legs[*].kind."""
    return re.sub(r"\[\d+\]", "[*]", path)


def _names_the_key(named: str, mutated: str, related: dict[str, set[str]]) -> bool:
    """True if an error naming `named` is about the mutated path (itself, a parent or child)."""
    if named == mutated or _within(mutated, named) or _within(named, mutated):
        return True
    for base, others in related.items():
        if _wild(mutated) == base or _within(_wild(mutated), base):
            w = _wild(named)
            if any(w == o or _within(w, o) for o in others):
                return True
    return False


def _within(child: str, parent: str) -> bool:
    """True if path `child` lies inside path `parent` (a.b.c in a.b, a.b[0] in a.b)."""
    return child.startswith(parent) and child[len(parent):][:1] in (".", "[")


# --- vessels ------------------------------------------------------------------------------------

VESSEL_RELATED = {
    "actuators.n_max_rps": {"actuators.n_min_rps"},
    "actuators.reverse_allowed": {"actuators.n_min_rps"},
    **{f"propeller.kq_k{i}": {"propeller.kq_k0", "propeller.kq_k1", "propeller.kq_k2"}
       for i in range(3)},
}
"""Cross-key rules: the K_Q fit is all or nothing; n_min < n_max, and n_min ≥ 0 unless reverse."""


def _vessel_key(path: Path, message: str) -> str:
    prefix = f"{path}: "
    assert message.startswith(prefix), message
    return message[len(prefix):].split(": ", 1)[0]


@budget(ci=200, cap=20_000)
@given(_case(VESSEL_DOCS))
def test_property_fuzz_mutated_vessel_file(
        tmp_path_factory: pytest.TempPathFactory, case: tuple[str, Mutation]) -> None:
    """A shipped vessel file with one key dropped, garbled or added loads or names that key."""
    name, mut = case
    doc = mut.apply(VESSEL_DOCS[name])
    path = tmp_path_factory.mktemp("vessel") / f"{name}.toml"
    path.write_text(tomli_w.dumps(doc))
    original = get(VESSEL_DOCS[name], mut.path) if mut.op != "add" else None
    try:
        vessel = load_vessel(path)
    except VesselFileError as exc:
        message = str(exc)
        assert one_line(message), message
        named = _vessel_key(path, message)
        assert _names_the_key(named, mut.named, VESSEL_RELATED), (mut, message)
        event(f"refused: {mut.op} {mut.kind}")
        return
    event(f"loaded: {mut.op} {mut.kind}")
    assert isinstance(vessel, Vessel)
    assert not non_finite_floats(vessel), (mut, non_finite_floats(vessel))
    if mut.op == "set" and mut.path[-1] == "value" and isinstance(original, float):
        assert mut.kind not in NOT_FINITE + NOT_A_NUMBER, (mut, "accepted")


# --- scenarios ----------------------------------------------------------------------------------

SCENARIO_RELATED = {
    "duration_s": {"plots.snapshot_times_s", "faults[*].time_s"},
    "control_period_s": {"dt_s"},
    "zone.d1_m": {"zone.d2_m"},
    "target.track": {"target.legs", "target.sine"},
    "target.legs[*].kind": {"target.legs[*].turn_rate_deg_s", "target.legs[*].speed_mps"},
    "vessel.controller": {"vessel.plant", "vessel.plant_perturb"},
    "vessel.plant": {"vessel.plant_perturb"},
}
"""Cross-key rules of sitl/scenario.py: faults and snapshots lie within the run, the control
period is a multiple of dt_s, d2 < d1, a track kind needs its own table, a leg kind its own
keys, perturbed fields must exist in the vessels named."""
PERMISSIVE = ("faults[*].params",)
"""Tables whose keys the parser does not know: fault params are checked by the fault
injector. (A [controller.<name>] table is checked on reading: known controller, known
settings.)"""


def _scenario_key(src: str, message: str) -> str:
    prefix = f"scenario {src}: "
    assert message.startswith(prefix), message
    rest = message[len(prefix):]
    if rest.startswith("["):
        table, _, rest = rest[1:].partition("] ")
        return f"{table}.{rest.split(': ', 1)[0]}"
    return rest.split(": ", 1)[0]


@budget(ci=200, cap=12_000)
@given(_case(SCENARIO_DOCS))
def test_property_fuzz_mutated_scenario_file(
        tmp_path_factory: pytest.TempPathFactory, case: tuple[str, Mutation]) -> None:
    """A shipped scenario with one key dropped, garbled or added loads or names that key."""
    name, mut = case
    doc = mut.apply(SCENARIO_DOCS[name])
    path = tmp_path_factory.mktemp("scenario") / f"{name}.toml"
    path.write_text(tomli_w.dumps(doc))
    original = get(SCENARIO_DOCS[name], mut.path) if mut.op != "add" else None
    try:
        scenario = load_scenario(path)
    except ScenarioError as exc:
        message = str(exc)
        assert one_line(message), message
        named = _scenario_key(str(path), message)
        assert _names_the_key(named, mut.named, SCENARIO_RELATED), (mut, message)
        event(f"refused: {mut.op} {mut.kind}")
        return
    event(f"loaded: {mut.op} {mut.kind}")
    assert isinstance(scenario, Scenario)
    assert not non_finite_floats(scenario), (mut, non_finite_floats(scenario))
    permissive = any(_wild(mut.named).startswith(p) for p in PERMISSIVE)
    if mut.op == "add":
        assert permissive, (mut, "unknown key accepted")
    if (mut.op == "set" and isinstance(original, int | float) and not isinstance(original, bool)
            and not permissive):
        assert mut.kind not in NOT_FINITE + NOT_A_NUMBER, (mut, "accepted")


# --- random bytes -------------------------------------------------------------------------------


@budget(ci=100, cap=5000)
@given(st.binary(max_size=300) | st.binary(max_size=300).map(
    lambda b: b.decode("utf-8", "replace").encode()))
def test_property_fuzz_random_bytes_as_vessel_and_scenario(
        tmp_path_factory: pytest.TempPathFactory, raw: bytes) -> None:
    """Random bytes (UTF-8 or not) in a .toml file give each loader's one-line error only."""
    folder = tmp_path_factory.mktemp("random")
    path = folder / "random.toml"
    path.write_bytes(raw)
    with pytest.raises(VesselFileError) as v_err:
        load_vessel(path)
    assert one_line(str(v_err.value)) and str(path) in str(v_err.value)
    with pytest.raises(ScenarioError) as s_err:
        load_scenario(path)
    assert one_line(str(s_err.value)) and str(path) in str(s_err.value)


# --- regressions: the exact inputs of bugs these tests found (all fixed) ------------------------


def _scenario_with(tmp_path: Path, name: str, edit: Any) -> Path:
    doc = tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text())
    edit(doc)
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


def _refused(loader: Any, path: Path, error: type[Exception], key: str) -> None:
    with pytest.raises(error) as err:
        loader(path)
    assert one_line(str(err.value)) and key in str(err.value), str(err.value)


def test_fuzz_bug_nan_snapshot_time_is_accepted(tmp_path: Path) -> None:
    """A NaN in [plots] snapshot_times_s is refused, naming the key."""
    path = _scenario_with(tmp_path, "paper-sine",
                          lambda d: d["plots"].__setitem__("snapshot_times_s", [24.0, math.nan]))
    _refused(load_scenario, path, ScenarioError, "snapshot_times_s")


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_fuzz_bug_non_finite_controller_override_is_accepted(tmp_path: Path, value: float) -> None:
    """A NaN or infinite [controller.bompc] value is refused, naming the key."""
    path = _scenario_with(tmp_path, "paper-sine",
                          lambda d: d["controller"]["bompc"].__setitem__("n_p", value))
    _refused(load_scenario, path, ScenarioError, "n_p")


@pytest.mark.parametrize(("key", "value"), [("range_time_constant_s", 0.0),
                                            ("range_time_constant_s", -3.6),
                                            ("speed_max_mps", -1.8),
                                            ("closing_speed_max_mps", -0.36)])
def test_fuzz_bug_guidance_values_are_unbounded(tmp_path: Path, key: str, value: float) -> None:
    """A [guidance] time constant ≤ 0 or a negative speed is refused, naming the key."""
    path = _scenario_with(tmp_path, "paper-sine", lambda d: d["guidance"].__setitem__(key, value))
    _refused(load_scenario, path, ScenarioError, key)


BIG = 10**400
"""A TOML integer literal beyond float range: tomllib reads it (the spec says to refuse it)."""


@pytest.mark.parametrize("where", ["duration_s", "plots.snapshot_times_s"])
def test_fuzz_bug_huge_integer_in_a_scenario(tmp_path: Path, where: str) -> None:
    """A 400-digit integer for a number is a one-line error naming the key."""
    def edit(d: dict[str, Any]) -> None:
        if where == "duration_s":
            d["duration_s"] = BIG
        else:
            d["plots"]["snapshot_times_s"] = [BIG]

    path = _scenario_with(tmp_path, "paper-sine", edit)
    _refused(load_scenario, path, ScenarioError, where.rsplit(".", 1)[-1])


@pytest.mark.parametrize(("section", "key"), [("particulars", "lpp_m"),
                                              ("propeller", "n_propellers")])
def test_fuzz_bug_huge_integer_in_a_vessel_file(tmp_path: Path, section: str, key: str) -> None:
    """A 400-digit integer for a coefficient is a one-line error naming the key."""
    doc = tomllib.loads((VESSEL_DIR / "dtmb5415_2m.toml").read_text())
    doc[section][key]["value"] = BIG
    path = tmp_path / "big.toml"
    path.write_text(tomli_w.dumps(doc))
    _refused(load_vessel, path, VesselFileError, f"{section}.{key}")


def test_fuzz_bug_vessel_file_that_is_not_utf8(tmp_path: Path) -> None:
    """A vessel file that is not UTF-8 is a one-line VesselFileError naming the file."""
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "b\xe5t"\n')
    _refused(load_vessel, path, VesselFileError, str(path))
