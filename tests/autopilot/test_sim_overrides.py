"""`autopilot sim` puts a scenario's [controller.<name>] settings into the daemon (BOMPC's,
flags included, and the PID's gains), and refuses one it cannot take with a line naming it;
a scenario file with an unknown controller or setting is refused when it is read.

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
from sitl.scenario import ScenarioError, load_scenario

_SCENARIO = Path(__file__).resolve().parents[2] / "sitl" / "scenarios" / "cross-set.toml"


def _scenario(tmp_path: Path, tables: str) -> Path:
    """cross-set with its [controller.bompc] table replaced by ``tables``."""
    text = _SCENARIO.read_text()
    path = tmp_path / "scenario.toml"
    path.write_text(text[: text.index("[controller.bompc]")] + tables)
    return path


def _simulate(scenario: Path, out: Path, controller: str = "bompc") -> dict[str, Any]:
    args = argparse.Namespace(
        scenario=load_scenario(str(scenario)), controller=controller, duration=5.0, seed=None,
        realtime=False, speed=1.0, gcs=[], out=None, json=False, no_plots=True,
        gnss_protocol="nmea", process_entry=False, param=[])
    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        return runner.run(simulate(args, out))


def test_flags_and_gains_reach_the_daemons_controller(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "[controller.bompc]\ncourse_from_forecast = true\n"
                               "water_speed_floor = true\ncurrent_gain = 0.1\n")
    daemon = _simulate(path, tmp_path / "run")["daemon"]
    assert daemon.params.get("MPC_TGT_CHORD") == 1
    assert daemon.params.get("MPC_FLOOR_WTR") == 1
    assert daemon.params.get("MPC_CUR_K") == pytest.approx(0.1)
    live = daemon.core.controller.params
    assert live.course_from_forecast and live.water_speed_floor
    assert live.current_gain == pytest.approx(0.1)


def test_a_setting_outside_its_parameters_range_is_refused_by_name(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "[controller.bompc]\ncurrent_gain = 5.0\n")  # MPC_CUR_K: 0..1
    with pytest.raises(ValueError, match=r"\[controller.bompc\] current_gain: MPC_CUR_K"):
        _simulate(path, tmp_path / "run")


def test_the_pids_gains_reach_the_daemons_pid(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "[controller.pid]\nheading_damping = 0.6\nspeed_speedup = 2.0\n")
    daemon = _simulate(path, tmp_path / "run", controller="pid")["daemon"]
    gains = daemon.core.controller.gains
    assert (gains.heading_damping, gains.speed_speedup) == (0.6, 2.0)


def test_the_pids_own_step_is_refused_by_the_daemon(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "[controller.pid]\ndt_s = 0.5\n")
    with pytest.raises(ValueError, match=r"\[controller.pid\] dt_s: the daemon's PID runs"):
        _simulate(path, tmp_path / "run", controller="pid")


@pytest.mark.parametrize(("table", "named"), [
    ("[controller.bompcc]\nq1 = 2.0\n", r"\[controller\] bompcc: unknown controller"),
    ("[controller.bompc]\nq11 = 2.0\n",
     r"\[controller.bompc\] q11: controller 'bompc' has no such setting \(did you mean 'q1'\?\)"),
    ("[controller.pid]\nkp_psi = 2.0\n", r"\[controller.pid\] kp_psi: controller 'pid'"),
])
def test_an_unknown_controller_or_setting_is_refused_on_reading(
        tmp_path: Path, table: str, named: str) -> None:
    path = _scenario(tmp_path, table)
    with pytest.raises(ScenarioError, match=named):
        load_scenario(str(path))


@pytest.mark.parametrize(("table", "named"), [
    ("[controller.bompc]\ncurrent_gain = true\n",
     r"\[controller.bompc\] current_gain: expected a number, got True"),
    ("[controller.bompc]\nwater_speed_floor = 1\n",
     r"\[controller.bompc\] water_speed_floor: expected true or false, got 1"),
    ("[controller.bompc]\nn_p = 4.5\n", r"\[controller.bompc\] n_p: expected an integer, got 4.5"),
    ("[controller.bompc]\nn_p = false\n", r"\[controller.bompc\] n_p: expected an integer"),
    ("[controller.bompc]\nsolver = \"osqp\"\n",
     r"\[controller.bompc\] solver: a text setting; not set from a scenario file"),
    ("[controller.pid]\nheading_damping = \"0.6\"\n",
     r"\[controller.pid\] heading_damping: expected a number, got '0.6'"),
])
def test_a_setting_of_the_wrong_kind_is_refused_on_reading(
        tmp_path: Path, table: str, named: str) -> None:
    """A flag takes true/false, a weight a number, a horizon an integer: a value of another
    kind (TOML's true is not 1.0 here) is a one-line error naming the setting, not a run on
    a value nobody meant."""
    path = _scenario(tmp_path, table)
    with pytest.raises(ScenarioError, match=named) as info:
        load_scenario(str(path))
    assert "\n" not in str(info.value)


def test_settings_of_the_right_kind_load(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "[controller.bompc]\nn_p = 6.0\nwater_speed_floor = true\n"
                               "current_gain = 0\n")
    overrides = dict(load_scenario(str(path)).overrides_for("bompc"))
    assert overrides == {"n_p": 6.0, "water_speed_floor": True, "current_gain": 0.0}
