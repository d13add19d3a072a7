"""`sitl run` and a scenario's [[faults]]: target faults applied, the rest refused in one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl import run_cli
from sitl.evaluate import run_scenario
from sitl.scenario import load_scenario
from tests.helpers.paths import REPO

SQUARE = (REPO / "sitl" / "scenarios" / "paper-square.toml").read_text()


def _with_fault(tmp_path: Path, kind: str, time_s: float = 50.0,
                duration_s: float = 30.0) -> Path:
    path = tmp_path / "faulty.toml"
    path.write_text(SQUARE
                    + f'\n[[faults]]\ntime_s = {time_s}\nkind = "{kind}"\n'
                      f"duration_s = {duration_s}\n")
    return path


@pytest.mark.parametrize("mode", [[], ["--json"]])
def test_a_fault_it_cannot_simulate_refuses_the_file_in_one_line(
        tmp_path: Path, mode: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """A GNSS fault needs the daemon: exit 2, one line on stderr naming it, nothing on stdout,
    in text and JSON mode alike."""
    path = _with_fault(tmp_path, "gnss_outage")
    code = run_cli.main(["--scenario", str(path), "--duration", "60", *mode])
    out = capsys.readouterr()
    assert code == 2 and out.out == ""
    lines = out.err.strip().splitlines()
    assert len(lines) == 1
    assert "gnss_outage" in lines[0] and "autopilot sim" in lines[0]


def test_a_target_dropout_is_applied(tmp_path: Path) -> None:
    """target_silent for 30 s from 50 s: the estimate freezes on the coast and the track is
    lost (Target failsafe, HOLD) once it is older than the timeout; without it, not."""
    sc = load_scenario(str(_with_fault(tmp_path, "target_silent")))
    faulty = run_scenario(sc, "pid", duration_s=120.0)
    clean = run_scenario(load_scenario("paper-square"), "pid", duration_s=120.0)
    assert any("lost at" in n for n in faulty.notes)
    assert not clean.notes
    s = faulty.series
    after = (s["t_s"] > 80.0)
    assert float(s["n_cmd_rps"][after][-1]) == 0.0
