"""The sitl command line: manoeuvres, vessel estimate, placeholders and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mpc.vessel import load_vessel
from sitl.cli import main


def test_turning_circle_json(capsys: pytest.CaptureFixture[str]) -> None:
    """--json prints the turning indices named in the issue."""
    assert main(["manoeuvre", "turning-circle", "--vessel", "dtmb5415", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("lpp_m", "approach_speed_mps", "advance_m", "transfer_m",
                "tactical_diameter_m", "steady_diameter_m", "steady_speed_mps",
                "time_to_90_s"):
        assert isinstance(data[key], float), key
    assert data["lpp_m"] == 142.0 and data["approach_speed_mps"] == pytest.approx(9.26)


def test_port_turn_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Negative --rudder turns to port; --out writes a PNG."""
    assert main(["manoeuvre", "turning-circle", "--vessel", "dtmb5415_2m", "--rudder", "-20",
                 "--speed", "1.0", "--json", "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["rudder_deg"] == -20.0 and data["approach_speed_mps"] == 1.0
    png = Path(data["plot"])
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_zigzag_text_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """zigzag prints overshoot1_deg, overshoot2_deg and period_s, as text or JSON."""
    vessel_file = Path(__file__).parents[2] / "mpc" / "vessels" / "kvlcc2_l7.toml"
    assert main(["manoeuvre", "zigzag", "--vessel", str(vessel_file), "--angle", "10"]) == 0
    text = capsys.readouterr().out
    assert "overshoot1_deg" in text and "period_s" in text
    assert main(["manoeuvre", "zigzag", "--vessel", "kvlcc2_l7", "--angle", "20", "--json",
                 "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"overshoot1_deg", "overshoot2_deg", "period_s"} <= set(data)
    assert Path(data["plot"]).exists()
    # The free-running tests' conditions: approach speed and the measured rev/s, held.
    assert main(["manoeuvre", "zigzag", "--vessel", "kvlcc2_l7", "--angle", "10",
                 "--speed", "1.179", "--rps", "10.4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["approach_n_rps"] == 10.4
    assert data["overshoot1_deg"] == pytest.approx(5.22, abs=0.05)


@pytest.mark.parametrize("group", ["run", "serve"])
def test_run_and_serve_refuse_an_unknown_scenario(group: str,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """sitl run / sitl serve with a scenario that does not exist: one line naming it, exit 2."""
    assert main([group, "--scenario", "no-such-scenario"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-scenario" in err[0]


@pytest.mark.parametrize(
    "argv",
    [
        ["manoeuvre", "turning-circle", "--vessel", "no_such_boat"],
        ["manoeuvre", "turning-circle", "--vessel", "kvlcc2_l7", "--rudder", "0"],
        ["manoeuvre", "turning-circle", "--vessel", "kvlcc2_l7", "--rudder", "60"],
        ["manoeuvre", "zigzag", "--vessel", "kvlcc2_l7", "--angle", "ten"],
        ["manoeuvre", "zigzag", "--vessel", "kvlcc2_l7"],
        ["manoeuvre", "zigzag", "--vessel", "kvlcc2_l7", "--angle", "10", "--rps", "99"],
        ["manoeuvre", "spin", "--vessel", "kvlcc2_l7"],
        ["vessel", "estimate", "--lpp", "10", "--beam", "3", "--draft", "1", "--cb", "2",
         "--speed", "2", "--out", "x.toml"],
        [],
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv: list[str],
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Every bad input gives exit status 2 and exactly one line on stderr."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error:")


def test_vessel_estimate_writes_a_loadable_file(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """sitl vessel estimate writes a vessel file the loader accepts, every value sourced."""
    out = tmp_path / "launch.toml"
    assert main(["vessel", "estimate", "--lpp", "12", "--beam", "3.6", "--draft", "0.9",
                 "--cb", "0.45", "--speed", "4.0", "--prop-diameter", "0.55",
                 "--rudder-rate", "20", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    v = load_vessel(out)
    assert v.name == "launch" and v.lpp_m == 12.0
    assert all(s.strip() for s in v.sources.values())
    assert main(["manoeuvre", "turning-circle", "--vessel", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["advance_m"] > 0.0


def test_vessel_list(capsys: pytest.CaptureFixture[str]) -> None:
    """sitl vessel list prints the shipped vessel names."""
    assert main(["vessel", "list"]) == 0
    assert "dtmb5415_2m" in capsys.readouterr().out.split()
