"""The campaign report: ratios seed by seed, every broken bound flagged, plots and markdown."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")

from sitl.campaign import ROW_KEYS, read_rows, write_part
from sitl.campaign_report import analyse, pareto_front
from sitl.cli import main


def _row(controller: str, seed: int, *, rms: float, rudder: float, prop: float, energy: float,
         rmin: float = 400.0, held: int = 0, params: str = "{}", status: str = "ok",
         scenario: str = "case") -> dict:
    row = dict.fromkeys(ROW_KEYS)
    row.update(cell_id=f"{scenario}-{controller}-{seed}-{abs(hash(params)) % 1000}",
               scenario=scenario, scenario_ref=f"standard/{scenario}",
               scenario_hash=(scenario * 16)[:16],
               params_hash=str(abs(hash(params)) % 10**16).rjust(16, "0"), params=params,
               controller=controller, seed=seed, engine="sitl", duration_s=None,
               zone_d2_m=300.0, status=status, error=None if status == "ok" else "boom",
               range_rms_m=rms, rudder_travel_deg=rudder, prop_travel_rps=prop,
               prop_energy_kj=energy, range_min_m=rmin, held_steps=held, code_version="test",
               host="h:1")
    return row


def test_ratios_are_taken_seed_by_seed_and_a_clean_cell_has_no_flags() -> None:
    rows = [_row("pid", s, rms=10.0, rudder=100.0, prop=20.0, energy=1000.0) for s in (1, 2)]
    rows += [_row("bompc", 1, rms=8.0, rudder=50.0, prop=10.0, energy=900.0),
             _row("bompc", 2, rms=9.0, rudder=40.0, prop=15.0, energy=950.0)]
    (cell,) = analyse(rows)
    assert cell.pairs == 2 and cell.flags == []
    assert cell.ratios["range_rms_m"] == pytest.approx([0.8, 0.9])
    assert cell.ratios["rudder_travel_deg"] == pytest.approx([0.5, 0.4])
    assert cell.ratios["prop_travel_rps"] == pytest.approx([0.5, 0.75])
    assert cell.ratios["prop_energy_kj"] == pytest.approx([0.9, 0.95])


def test_every_bound_broken_is_flagged() -> None:
    rows = [_row("pid", s, rms=10.0, rudder=100.0, prop=20.0, energy=1000.0, rmin=310.0)
            for s in (1, 2, 3)]
    rows += [_row("bompc", 1, rms=12.0, rudder=70.0, prop=10.0, energy=1100.0, rmin=290.0),
             _row("bompc", 2, rms=11.0, rudder=65.0, prop=10.0, energy=1050.0, held=3),
             _row("bompc", 3, rms=1.0, rudder=1.0, prop=1.0, energy=1.0, status="failed")]
    (cell,) = analyse(rows)
    text = "\n".join(cell.flags)
    assert "bompc seed 3 failed: boom" in text
    assert "mean range RMS 11.5 m > PID's 10 m" in text
    assert "rudder travel 68% of PID's (> 60%)" in text
    assert "propeller energy 108% of PID's (> 100%)" in text
    assert "seed 1: min range 290 m < d2 300 m (PID's 310 m)" in text
    assert "seed 2: 3 held steps" in text
    assert cell.pairs == 2  # the failed seed is not a pair


def test_inside_d2_is_not_flagged_where_the_pid_is_inside_too() -> None:
    rows = [_row("pid", 1, rms=10.0, rudder=100.0, prop=20.0, energy=1000.0, rmin=250.0),
            _row("bompc", 1, rms=9.0, rudder=50.0, prop=10.0, energy=900.0, rmin=280.0)]
    assert analyse(rows)[0].flags == []


def test_a_bompc_row_pairs_with_the_pid_run_under_the_same_scenario_overrides() -> None:
    # A tracker override reaches both controllers; a controller.bompc one only BOMPC. Each
    # BOMPC row must be set against the PID run with its tracker, whatever the rows' order.
    singer, imm = '{"sensors.target.tracker": "singer"}', '{"sensors.target.tracker": "imm"}'
    rows = [_row("pid", 1, rms=10.0, rudder=100.0, prop=20.0, energy=1000.0, params=singer),
            _row("pid", 1, rms=20.0, rudder=200.0, prop=40.0, energy=2000.0, params=imm)]
    for chord in ("false", "true"):
        for tracker in ("singer", "imm"):
            params = json.dumps({"controller.bompc.course_from_forecast": chord == "true",
                                 "sensors.target.tracker": tracker}, sort_keys=True)
            rows.append(_row("bompc", 1, rms=5.0, rudder=50.0, prop=10.0, energy=500.0,
                             params=params))
    cells = analyse(rows)
    assert len(cells) == 4
    for cell in cells:
        want = 0.5 if '"singer"' in cell.params else 0.25
        assert cell.ratios["range_rms_m"] == pytest.approx([want]), cell.params
        assert cell.ratios["prop_energy_kj"] == pytest.approx([want]), cell.params


def test_pareto_front_keeps_the_points_nothing_beats_on_both_axes() -> None:
    pts = [(1.0, 5.0), (2.0, 2.0), (3.0, 3.0), (5.0, 1.0), (2.0, 2.0)]
    assert pareto_front(pts) == [0, 1, 3, 4]


def test_the_report_command_writes_markdown_and_a_pareto_plot_per_scenario(
        tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    parts = tmp_path / "res" / "parts"
    parts.mkdir(parents=True)
    for scen in ("alpha", "beta"):
        write_part(parts, _row("pid", 1, rms=10.0, rudder=100.0, prop=20.0, energy=1000.0,
                               scenario=scen))
        for n_p, rms in ((5, 8.0), (8, 12.0)):
            write_part(parts, _row("bompc", 1, rms=rms, rudder=50.0, prop=10.0, energy=900.0,
                                   scenario=scen,
                                   params=json.dumps({"controller.bompc.n_p": n_p})))
    assert main(["campaign", "report", str(tmp_path / "res")]) == 0
    out = capsys.readouterr().out
    assert "| alpha | n_p=5 | 1 | 80% ± 0% (80%–80%) | 50% ± 0% (50%–50%)" in out
    assert "alpha (n_p=8): mean range RMS 12 m > PID's 10 m" in out
    assert "Bounds broken (2 of 4 cells)" in out
    # Two parameter sets: each one's count over the scenarios, fewest broken first.
    assert ("| n_p=5 | 2 | 0 | 2 |\n| n_p=8 | 2 | 2 | 0 |" in out)
    report = tmp_path / "res" / "report"
    assert (report / "report.md").read_text().startswith("# Campaign report")
    for scen in ("alpha", "beta"):
        png = (report / f"pareto_{scen}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert main(["campaign", "report", str(tmp_path / "nothing")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_two_scenario_files_of_one_name_keep_their_own_rows_and_plots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The built-in radar-sparse and standard/radar-sparse are different files of one name:
    # each is labelled by the reference it was given by, never merged into the other's.
    parts = tmp_path / "res" / "parts"
    parts.mkdir(parents=True)
    for ref, rms_b in (("radar-sparse", 8.0), ("standard/radar-sparse", 12.0)):
        for ctrl, rms in (("pid", 10.0), ("bompc", rms_b)):
            row = _row(ctrl, 1, rms=rms, rudder=100.0, prop=20.0, energy=1000.0,
                       scenario="radar-sparse")
            row.update(scenario_ref=ref, scenario_hash=(ref.replace("/", "") * 4)[:16],
                       cell_id=f"{ref.replace('/', '-')}-{ctrl}")
            write_part(parts, row)
    cells = analyse(read_rows(tmp_path / "res"))
    assert sorted((c.scenario, c.ratios["range_rms_m"][0]) for c in cells) == [
        ("radar-sparse", pytest.approx(0.8)), ("standard/radar-sparse", pytest.approx(1.2))]
    assert main(["campaign", "report", str(tmp_path / "res")]) == 0
    out = capsys.readouterr().out
    assert "| radar-sparse | defaults |" in out and "| standard/radar-sparse | defaults |" in out
    report = tmp_path / "res" / "report"
    assert sorted(p.name for p in report.glob("pareto_*.png")) == [
        "pareto_radar-sparse.png", "pareto_standard_radar-sparse.png"]
