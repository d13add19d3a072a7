"""The zero-thrust floor at the speed through the water (docs/decisions.md D33).

In a 2 m/s following current own ship makes 3-4 m/s through the water at 5-6 m/s over the
ground. A floor computed from the speed over the ground (the default) sits well above the
rev/s where the propeller stops giving thrust, so whenever BOMPC is ahead it pushes: the
ahead half of its ahead/astern cycle costs thrust it does not want. With the floor at the
speed through the water (the surge disturbance read as a current) the ahead propeller runs
closer to idle, at the same tracking.
"""

from __future__ import annotations

from sitl.evaluate import run_scenario

SCENARIO = "standard/following-current"
D2_M = 300.0
"""The scenario's inner zone edge."""


def test_a_following_current_costs_less_energy_with_the_floor_at_the_water_speed() -> None:
    over_ground = run_scenario(SCENARIO, "bompc", seed=1)
    through_water = run_scenario(SCENARIO, "bompc", seed=1, water_speed_floor=True)
    assert through_water.metrics["prop_energy_kj"] < 0.85 * over_ground.metrics["prop_energy_kj"]
    # ...at much the same tracking, inside the zone throughout.
    assert through_water.metrics["range_rms_m"] < 1.1 * over_ground.metrics["range_rms_m"]
    assert through_water.metrics["in_zone_fraction"] == 1.0
    assert through_water.metrics["range_min_m"] > D2_M
    assert through_water.held_steps == 0
