"""`sitl run` and `autopilot sim` measure the same system, and a 0.2 Hz radar is no fault.

Both take the scenario's target through the same path (the source's bytes, the driver's
decoder, mpc.tracker.TargetFeed) with the same target noise (one SeedSequence, spawned
alike). What differs is the daemon's own-ship navigation (two GNSS antennas, baseline
heading) against the evaluator's noisy truth, and the operator's arming before FOLLOW, so
the metrics agree within PARITY_TOLERANCE, not exactly. Runs are cut to DURATION_S to keep
the test short on two cores.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from autopilot.sim import simulate
from autopilot.vtime import VirtualTimeEventLoop
from sitl.evaluate import run_scenario
from sitl.scenario import Scenario, builtin_scenarios, load_scenario, suite_scenarios

DURATION_S = 200.0
PARITY_TOLERANCE = {
    # metric: (absolute, relative): |a − b| ≤ absolute + relative × max(|a|, |b|)
    "range_rms_m": (2.0, 0.25),
    "range_min_m": (5.0, 0.05),
    "in_zone_fraction": (0.05, 0.0),
    "settle_s": (10.0, 0.15),
}
"""How far `sitl run` and `autopilot sim` may differ, metric by metric."""


def _sim(sc: Scenario, run_dir: Path, duration_s: float | None) -> tuple[dict[str, Any], set]:
    failsafes: set[str] = set()
    args = argparse.Namespace(
        scenario=sc, controller="bompc", duration=duration_s, seed=None, realtime=False,
        speed=1.0, gcs=["udpin:127.0.0.1:0"], out=None, json=True, no_plots=True,
        gnss_protocol="nmea",
        step_listeners=[lambda report: failsafes.update(report.failsafes)])
    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        out = runner.run(simulate(args, run_dir))
    return out, failsafes


def _close(key: str, a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    absolute, relative = PARITY_TOLERANCE[key]
    return abs(a - b) <= absolute + relative * max(abs(a), abs(b))


MARGINAL = {
    "standard/sine-2m-12s": "BOMPC is marginal on the 2 m model's 12 s sine (inside d2 on every "
    "seed in both engines, rudder travel ~10x the PID's). The engines' own-ship navigation "
    "differs (the daemon's heading from two RTK antennas 1.6 m apart, ~1 deg a fix, against "
    "the evaluator's 0.5 deg noise), and the in-zone fraction of a range that hovers at d2 "
    "parts (0.08 against 0.53 over 200 s; range RMS 3.0 against 2.3 m)",
}
"""Scenarios where the two engines are known to part, and why (strict: a fix shows)."""


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=MARGINAL[n])) if n in MARGINAL
    else n for n in (*builtin_scenarios(), *suite_scenarios("standard"))])
def test_sitl_run_and_autopilot_sim_agree(name: str, tmp_path: Path) -> None:
    """On every built-in scenario and the standard suite the two give the same metrics
    within the tolerance."""
    sc = load_scenario(name)
    out, _ = _sim(sc, tmp_path, DURATION_S)
    sim_m = out["result"].metrics
    run_m = run_scenario(sc, "bompc", duration_s=DURATION_S).metrics
    off = {k: (sim_m[k], run_m[k]) for k in PARITY_TOLERANCE if not _close(k, sim_m[k],
                                                                            run_m[k])}
    assert not off, f"{name}: autopilot sim vs sitl run differ: {off}"


def test_a_slow_radar_without_faults_raises_no_failsafe_and_keeps_its_link(
        tmp_path: Path) -> None:
    """radar-sparse's 0.2 Hz radar with its dropouts removed: the daemon's target link never
    drops (one connection for the whole run) and the Target failsafe never fires."""
    sc = dataclasses.replace(load_scenario("radar-sparse"), faults=())
    out, failsafes = _sim(sc, tmp_path, 300.0)
    assert "Target" not in failsafes
    assert out["world"].connections["target"] == 1
    assert out["follow_t_s"] is not None


def test_a_scenario_sets_the_target_timeout_the_operator_allows_in_both_engines(
        tmp_path: Path) -> None:
    """standard/radar-sparse allows its radar's track 30 s of coasting ([sensors.target]
    target_timeout_s): the IMM coasts through its first 20 s dropout (25 s between fixes)
    with no Target failsafe in either engine; with the default timeout (three 5 s periods)
    both hold the ship."""
    base = load_scenario("standard/radar-sparse")
    assert base.target_source.target_timeout_s == 30.0
    imm = dataclasses.replace(base, target_source=dataclasses.replace(
        base.target_source, tracker="imm"))
    out, failsafes = _sim(imm, tmp_path / "allowed", 200.0)
    assert out["daemon"].params.get("FS_TGT_TMO") == 30.0
    assert "Target" not in failsafes
    assert run_scenario(imm, "pid", duration_s=200.0).notes == []
    strict = dataclasses.replace(imm, target_source=dataclasses.replace(
        imm.target_source, target_timeout_s=None))
    _, failsafes = _sim(strict, tmp_path / "default", 200.0)
    assert "Target" in failsafes
    assert any("target track lost" in n for n in run_scenario(strict, "pid",
                                                                 duration_s=200.0).notes)


def test_a_track_made_again_within_the_timeout_holds_neither_engine(tmp_path: Path) -> None:
    """standard/radar-sparse with the default Singer filter: after the first dropout the
    filter restarts and has no track until a fix gives it a velocity again, but its last fix
    is younger than the Target timeout, so neither the daemon nor the evaluator holds the
    ship (the evaluator once held it for good at 160 s: range RMS 336 m against 33 m)."""
    sc = load_scenario("standard/radar-sparse")
    assert sc.target_source.tracker == "singer"
    out, failsafes = _sim(sc, tmp_path, None)
    run = run_scenario(sc, "bompc")
    assert "Target" not in failsafes
    assert run.notes == []
    sim_m = out["result"].metrics
    for key in PARITY_TOLERANCE:
        assert _close(key, sim_m[key], run.metrics[key]), (key, sim_m[key], run.metrics[key])


def test_a_scenario_turns_on_the_weave_forecast_in_both_engines(tmp_path: Path) -> None:
    """[sensors.target] weave = true reaches the daemon's `[target] weave` (its feed fits the
    zig-zag's swing and turns its forecasts) and the evaluator's feed, and the two engines
    still agree on the metrics."""
    from sitl.evaluate import _TargetLink
    from sitl.plant import Plant
    from sitl.target import TargetTrajectory

    base = load_scenario("zigzag")
    sc = dataclasses.replace(base, target_source=dataclasses.replace(
        base.target_source, tracker="imm", weave=True))
    out, _ = _sim(sc, tmp_path, 300.0)
    feed = out["daemon"].core.tracker._filter
    assert feed.weave is not None and feed.weave.fits > 0
    link = _TargetLink(sc, TargetTrajectory(sc.target, 10.0), Plant.from_scenario(sc),
                       np.random.default_rng(0))
    assert link.feed.weave is not None
    off = dataclasses.replace(sc, target_source=dataclasses.replace(sc.target_source,
                                                                    weave=False))
    assert _TargetLink(off, TargetTrajectory(off.target, 10.0), Plant.from_scenario(off),
                       np.random.default_rng(0)).feed.weave is None
    run_m = run_scenario(sc, "bompc", duration_s=300.0).metrics
    sim_m = out["result"].metrics
    far = {k: (sim_m[k], run_m[k]) for k in PARITY_TOLERANCE if not _close(k, sim_m[k],
                                                                            run_m[k])}
    assert not far, f"zigzag with the weave: autopilot sim vs sitl run differ: {far}"
