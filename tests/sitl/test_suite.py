"""The standard suite: every scenario loads, says what it tests, and the paper copies match."""

from __future__ import annotations

import dataclasses
from importlib import resources

import numpy as np
import pytest

from sitl.scenario import ScenarioError, builtin_suites, load_scenario, suite_scenarios


def test_the_standard_suite_has_at_least_twelve_scenarios_that_load() -> None:
    names = suite_scenarios("standard")
    assert "standard" in builtin_suites()
    assert len(names) >= 12
    for name in names:
        sc = load_scenario(name)
        assert sc.duration_s > 0.0
        assert sc.name == name.split("/")[1]


def test_every_standard_scenario_opens_with_a_comment_saying_what_it_tests() -> None:
    folder = resources.files("sitl") / "suites" / "standard"
    for entry in folder.iterdir():
        if entry.name.endswith(".toml"):
            first = entry.read_text().splitlines()[0]
            assert first.startswith("# Tests: "), entry.name


@pytest.mark.parametrize("name", ["paper-square", "paper-sine"])
def test_the_suite_copies_of_the_paper_cases_equal_the_built_ins(name: str) -> None:
    a = load_scenario(name)
    b = load_scenario(f"standard/{name}")
    assert dataclasses.replace(b, source=a.source) == a


def test_a_suite_folder_on_disk_lists_its_files(tmp_path) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "b.toml").write_text("")
    (tmp_path / "a.toml").write_text("")
    assert suite_scenarios(str(tmp_path)) == [str(tmp_path / "a.toml"), str(tmp_path / "b.toml")]


def test_unknown_suites_and_members_are_one_line_errors() -> None:
    with pytest.raises(ScenarioError, match="no such built-in suite or folder"):
        suite_scenarios("nonesuch")
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario("standard/nonesuch")


def test_the_sparse_radar_drops_its_fixes_in_the_turns() -> None:
    """target_silent faults are acted on by the evaluator: no fix reaches the filter."""
    from sitl.evaluate import run_scenario

    sc = load_scenario("standard/radar-sparse")
    assert [f.kind for f in sc.faults] == ["target_silent", "target_silent"]
    quiet = dataclasses.replace(sc, faults=())
    a = run_scenario(sc, "pid", duration_s=160.0)
    b = run_scenario(quiet, "pid", duration_s=160.0)
    # Every fault acted on, and no HOLD: the file lets the track coast 30 s before the
    # Target failsafe (the dropout leaves 25 s between fixes; tests/system/test_parity.py).
    assert a.notes == []
    # The 20 s dropout starts at 132 s: the estimate is coasted, so the runs part there.
    k = round(131.0 / sc.dt_s)
    assert np.array_equal(a.series["est_x_m"][:k], b.series["est_x_m"][:k], equal_nan=True)
    assert a.series["est_x_m"][-1] != b.series["est_x_m"][-1]


def test_sitl_run_takes_a_suite_and_prints_one_row_per_scenario_and_controller(
        tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    import json
    import shutil

    from sitl.cli import main

    src = resources.files("sitl") / "suites" / "standard"
    for name in ("turn-reversals", "paper-sine"):
        shutil.copy(str(src / f"{name}.toml"), tmp_path / f"{name}.toml")
    assert main(["run", "--suite", str(tmp_path), "--controller", "both", "--duration", "3",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert sorted(out) == ["paper-sine", "turn-reversals"]
    assert sorted(out["paper-sine"]) == ["bompc", "pid"]
    assert out["paper-sine"]["pid"]["sim_s"] == 3.0
    assert main(["run", "--suite", "nonesuch"]) == 2
    assert "no such built-in suite" in capsys.readouterr().err


def test_autopilot_sim_takes_a_suite_and_writes_one_run_folder_per_scenario(
        tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    import json
    import shutil

    from autopilot.cli import main

    src = resources.files("sitl") / "suites" / "standard"
    suite = tmp_path / "suite"
    suite.mkdir()
    for name in ("turn-reversals", "paper-sine"):
        shutil.copy(str(src / f"{name}.toml"), suite / f"{name}.toml")
    out = tmp_path / "runs"
    assert main(["sim", "--suite", str(suite), "--duration", "3", "--no-plots", "--json",
                 "--out", str(out)]) == 0
    lines = [json.loads(ln) for ln in capsys.readouterr().out.splitlines() if ln.startswith("{")]
    assert len(lines) == 2 and all(m["sim_s"] == 3.0 for m in lines)
    assert sorted(p.name for p in out.iterdir()) == ["paper-sine", "turn-reversals"]
    assert all((out / n / "metrics.json").is_file() for n in ("paper-sine", "turn-reversals"))
