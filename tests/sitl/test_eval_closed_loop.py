"""The closed-loop evaluator: PID on paper-square, determinism, run folders and `sitl run`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sitl import run_cli
from sitl.evaluate import SERIES_KEYS, RunResult, run_many, run_scenario
from sitl.metrics import METRIC_KEYS, metrics_deterministic, metrics_json
from sitl.plots import write_comparison_folder, write_run_folder

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def pid_square() -> RunResult:
    """The PID on the paper's square-wave scenario, run once for the module."""
    return run_scenario("paper-square", "pid")


def test_pid_holds_the_zone_on_paper_square(pid_square: RunResult) -> None:
    """The PID baseline settles, stays in the zone and never closes inside d2."""
    m = pid_square.metrics
    assert m["settle_s"] is not None and m["settle_s"] <= 90.0
    assert m["in_zone_fraction"] >= 0.95
    assert m["range_min_m"] > pid_square.scenario.zone.d2_m
    assert m["range_rms_m"] < 60.0
    assert m["held_steps"] == 0


def test_series_are_complete_and_consistent(pid_square: RunResult) -> None:
    """Every column has one finite row per plant step; commands respect the actuators."""
    s = pid_square.series
    sc = pid_square.scenario
    n = round(sc.duration_s / sc.dt_s) + 1
    assert tuple(s) == SERIES_KEYS
    assert all(s[k].shape == (n,) for k in SERIES_KEYS)
    # The radar's first sweep (t = 0) comes before own ship's first fix and cannot be
    # placed; the track comes with the second sweep (2.5 s), and the estimate and the
    # guidance's references are recorded from the first control step after it (3 s).
    # Every other column is finite from the first row.
    engaged = s["t_s"] >= 3.0 - 1e-9
    late = ("est_x_m", "est_y_m", "est_course_rad", "est_speed_mps", "psi_h_rad", "u_h_mps")
    assert all(np.all(np.isfinite(s[k])) for k in SERIES_KEYS if k not in late)
    assert all(np.all(np.isfinite(s[k][engaged])) and np.all(np.isnan(s[k][~engaged]))
               for k in late)
    assert np.allclose(np.diff(s["t_s"]), sc.dt_s)
    from mpc.vessel import load_vessel

    v = load_vessel(sc.vessel.plant)
    assert np.all(np.abs(s["delta_rad"]) <= v.rudder_max_rad + 1e-9)
    assert np.all(np.abs(np.diff(s["delta_rad"])) <= v.rudder_rate_max_rad_s * sc.dt_s + 1e-9)
    assert np.all((s["n_rps"] >= v.n_min_rps - 1e-9) & (s["n_rps"] <= v.n_max_rps + 1e-9))
    # One step a period from the first with a track (3 s): steps 0-2 have none.
    assert pid_square.step_ms.size == round(sc.duration_s / sc.control_period_s) - 3
    # The target filter's estimate follows the truth (radar at 0.4 Hz).
    err = np.hypot(s["est_x_m"] - s["tgt_x_m"], s["est_y_m"] - s["tgt_y_m"])[engaged]
    assert float(np.median(err)) < 10.0


def test_same_seed_gives_identical_metrics_json() -> None:
    """Two runs with one seed serialise byte-identically (wall-clock keys dropped)."""
    a = run_scenario("paper-square", "pid", duration_s=150.0, seed=3)
    b = run_scenario("paper-square", "pid", duration_s=150.0, seed=3)
    c = run_scenario("paper-square", "pid", duration_s=150.0, seed=4)
    ja = metrics_json(metrics_deterministic(a.metrics))
    assert ja == metrics_json(metrics_deterministic(b.metrics))
    assert ja != metrics_json(metrics_deterministic(c.metrics))
    assert np.array_equal(a.series["x_m"], b.series["x_m"])


def test_perturbed_plant_differs_from_the_model() -> None:
    """paper-square's plant is a perturbed copy: the run differs from an unperturbed one."""
    import dataclasses

    from sitl.scenario import load_scenario

    sc = load_scenario("paper-square")
    plain = dataclasses.replace(sc, vessel=dataclasses.replace(sc.vessel, plant_perturb=()))
    a = run_scenario(sc, "pid", duration_s=60.0)
    b = run_scenario(plain, "pid", duration_s=60.0)
    assert not np.array_equal(a.series["u_mps"], b.series["u_mps"])


def test_run_folder_has_metrics_csv_and_pngs(pid_square: RunResult, tmp_path: Path) -> None:
    """write_run_folder writes metrics.json, the CSV and three non-empty PNG figures."""
    paths = write_run_folder(pid_square, tmp_path / "run")
    names = {p.name for p in paths}
    assert names == {"metrics.json", "timeseries.csv", "fig2_tracks.png",
                     "fig3_range_speed_propeller.png", "fig4_heading_rudder.png"}
    for p in paths:
        assert p.stat().st_size > 0
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000
    info = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert tuple(info["metrics"]) == METRIC_KEYS and info["controller"] == "pid"
    header = (tmp_path / "run" / "timeseries.csv").read_text().splitlines()[0]
    assert header.split(",") == list(SERIES_KEYS)


def test_comparison_folder_has_fig7(tmp_path: Path) -> None:
    """With two controllers the folder gets one sub-folder each and Fig. 7."""
    results = run_many("paper-sine", ["pid", "pid"], duration_s=20.0)
    second = run_scenario("paper-sine", "pid", duration_s=20.0, speed_speedup=2.0)
    paths = write_comparison_folder({"pid": results["pid"], "pid-slow": second}, tmp_path)
    fig7 = tmp_path / "fig7_comparison.png"
    assert fig7 in paths and fig7.read_bytes()[:8] == PNG_MAGIC
    assert set(json.loads((tmp_path / "metrics.json").read_text())) == {"pid", "pid-slow"}


def test_cli_json_output(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """`sitl run --json` prints the metrics as JSON and exits 0; --out writes the folder."""
    code = run_cli.main(["--scenario", "paper-square", "--controller", "pid", "--duration",
                         "60", "--seed", "2", "--json", "--out", str(tmp_path)])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert tuple(data) == METRIC_KEYS and data["sim_s"] == 60.0
    assert (tmp_path / "fig3_range_speed_propeller.png").exists()


def test_cli_table_output(capsys: pytest.CaptureFixture[str]) -> None:
    """Without --json the metrics are a readable table, one row per metric."""
    assert run_cli.main(["--scenario", "straight", "--controller", "pid", "--duration",
                         "30"]) == 0
    out = capsys.readouterr().out
    assert "settle_s" in out and "prop_energy_kj" in out and "pid" in out


@pytest.mark.parametrize(
    "argv",
    [
        ["--scenario", "no-such-scenario", "--controller", "pid"],
        ["--scenario", "paper-square", "--controller", "pid", "--duration", "-5"],
        ["--scenario", "paper-square", "--controller", "lqr"],
        ["--scenario", "paper-square", "--seed", "x"],
    ],
)
def test_cli_bad_input_is_one_line_exit_2(capsys: pytest.CaptureFixture[str],
                                          argv: list[str]) -> None:
    """A bad scenario, duration, controller or seed is one line on stderr and exit 2."""
    assert run_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.strip()


def test_run_registers_on_a_sitl_style_parser(capsys: pytest.CaptureFixture[str]) -> None:
    """add_parser(subparsers) gives a `run` subcommand whose handler returns the exit code."""
    import argparse

    parser = argparse.ArgumentParser(prog="sitl")
    sub = parser.add_subparsers(dest="group", required=True)
    run_cli.add_parser(sub)
    args = parser.parse_args(["run", "--scenario", "straight", "--controller", "pid",
                              "--duration", "10", "--json"])
    assert args.handler(args) == 0
    assert json.loads(capsys.readouterr().out)["sim_s"] == 10.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-sine", "straight", "u-turn", "stop-and-go"])
def test_every_builtin_runs_with_the_pid(name: str) -> None:
    """Each built-in scenario runs to the end with the PID, with finite metrics."""
    r = run_scenario(name, "pid")
    assert r.metrics["sim_s"] == r.scenario.duration_s
    assert r.metrics["held_steps"] == 0
