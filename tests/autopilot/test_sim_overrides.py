"""`autopilot sim` puts a scenario's [controller.bompc] settings into the daemon, flags
included, and refuses one its parameter cannot take with a line naming the key.

A flag is `true`/`false` in a scenario file and 1/0 as its parameter (MPC_TGT_CHORD,
MPC_FLOOR_WTR); a flag the parameter store refused used to be dropped without a word, so
the daemon ran without it while `sitl run` ran with it.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any

import pytest

from autopilot.sim import simulate
from autopilot.vtime import VirtualTimeEventLoop
from sitl.scenario import load_scenario

_SCENARIO = Path(__file__).resolve().parents[2] / "sitl" / "scenarios" / "cross-set.toml"


def _scenario(tmp_path: Path, bompc_table: str) -> Path:
    """cross-set with its [controller.bompc] table replaced by ``bompc_table``."""
    text = _SCENARIO.read_text()
    head = text[: text.index("[controller.bompc]")]
    path = tmp_path / "scenario.toml"
    path.write_text(head + "[controller.bompc]\n" + bompc_table)
    return path


def _simulate(scenario: Path, out: Path) -> dict[str, Any]:
    args = argparse.Namespace(
        scenario=load_scenario(str(scenario)), controller="bompc", duration=5.0, seed=None,
        realtime=False, speed=1.0, gcs=[], out=None, json=False, no_plots=True,
        gnss_protocol="nmea", process_entry=False, param=[])
    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        return runner.run(simulate(args, out))


def test_flags_and_gains_reach_the_daemons_controller(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "course_from_forecast = true\nwater_speed_floor = true\n"
                               "current_gain = 0.1\n")
    daemon = _simulate(path, tmp_path / "run")["daemon"]
    assert daemon.params.get("MPC_TGT_CHORD") == 1
    assert daemon.params.get("MPC_FLOOR_WTR") == 1
    assert daemon.params.get("MPC_CUR_K") == pytest.approx(0.1)
    live = daemon.core.controller.params
    assert live.course_from_forecast and live.water_speed_floor
    assert live.current_gain == pytest.approx(0.1)


def test_a_setting_outside_its_parameters_range_is_refused_by_name(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "current_gain = 5.0\n")  # MPC_CUR_K is 0..1
    with pytest.raises(ValueError, match=r"\[controller.bompc\] current_gain: MPC_CUR_K"):
        _simulate(path, tmp_path / "run")
