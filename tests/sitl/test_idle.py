"""Idling the propeller below the zero-thrust floor (docs/decisions.md D38).

In a 2 m/s following current own ship makes 3-4 m/s through the water at 5-6 m/s over the
ground. AHEAD's floor, from the speed over the ground, sits above the rev/s where the
propeller really stops giving thrust, so a BOMPC held at that floor still pushes, then
brakes astern for what it pushed: an ahead/astern cycle that costs more energy than the
PID, which idles in between. With ``idle`` BOMPC idles at 0 rev/s wherever its QP rests on
the floor (to the model the same plan: no thrust either way).
"""

from __future__ import annotations

import numpy as np

from sitl.evaluate import run_scenario

SCENARIO = "standard/following-current"
D2_M = 300.0
"""The scenario's inner zone edge."""


def _astern_entries(n_cmd: np.ndarray) -> int:
    astern = n_cmd < 0.0
    return int(np.sum(astern[1:] & ~astern[:-1]))


def test_idling_spends_no_more_energy_than_the_pid_in_a_following_current() -> None:
    pid = run_scenario(SCENARIO, "pid", seed=1)
    held = run_scenario(SCENARIO, "bompc", seed=1)
    idle = run_scenario(SCENARIO, "bompc", seed=1, idle=True)
    assert held.metrics["prop_energy_kj"] > 1.3 * pid.metrics["prop_energy_kj"]
    assert idle.metrics["prop_energy_kj"] <= pid.metrics["prop_energy_kj"]
    # ...still tracking better than the PID, inside the zone throughout, never held.
    assert idle.metrics["range_rms_m"] < pid.metrics["range_rms_m"]
    assert idle.metrics["in_zone_fraction"] == 1.0
    assert idle.metrics["range_min_m"] > D2_M
    assert idle.held_steps == 0
    # The astern pulses of the cycle are fewer.
    assert _astern_entries(idle.series["n_cmd_rps"]) < _astern_entries(held.series["n_cmd_rps"])


def test_an_idling_propeller_is_at_0_or_on_its_way_there_or_back() -> None:
    """While idle the command is 0 rev/s, or on a full-rate ramp to or from it: never a
    standing n in the dead zone between 0 and the floor."""
    run = run_scenario(SCENARIO, "bompc", seed=1, idle=True)
    n = run.series["n_cmd_rps"][::10]  # the 1 Hz commands (dt 0.1 s)
    rate = 0.5  # the 5415 file's rev/s per s, × T_c = 1 s
    standing = (n > 1e-9) & (n < 0.45)  # below every floor this run sees (0.50-0.92 rev/s)
    steady = np.abs(np.diff(n, prepend=n[0])) < 0.5 * rate
    assert np.mean(n == 0.0) > 0.2  # it does idle
    assert not np.any(standing & steady)
