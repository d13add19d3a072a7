"""BOMPC in a steady cross-set at full scale, with its cross-set settings (the scenario
file's [controller.bompc]: both observers on, the target's course from the forecast; the
target tracked by the IMM): no range offset and no rudder limit cycle, on seeds 1-5.

sitl/scenarios/cross-set.toml: DTMB 5415 behind a target running straight north, a 2 m/s
current on one beam and a 15 m/s wind on the other. Without the current and yaw-moment
observers (docs/decisions.md D25) BOMPC held the range ~11 m RMS off d_opt over the last
third and its rudder hunted between two standing angles.
"""

from __future__ import annotations

import pytest

from sitl.evaluate import run_scenario


@pytest.fixture(scope="module", params=[1, 2, 3, 4, 5])
def cross_set(request: pytest.FixtureRequest) -> dict[str, float]:
    """BOMPC's metrics on the cross-set scenario, one seed each."""
    return run_scenario("cross-set", "bompc", seed=request.param).metrics


def test_cross_set_holds_the_range(cross_set: dict[str, float]) -> None:
    """Range RMS over the last third ≤ 3 m, never inside d2, no held steps."""
    assert cross_set["tail_range_rms_m"] <= 3.0
    assert cross_set["range_min_m"] >= 300.0
    assert cross_set["held_steps"] == 0


def test_cross_set_no_rudder_limit_cycle(cross_set: dict[str, float]) -> None:
    """A standing rudder: its spread over the last third is at most 1° (a cycle: ≥ 2.5°),
    and it reverses at most twice a minute (the PID, trimming, 8-9 times)."""
    assert cross_set["tail_rudder_std_deg"] <= 1.0
    assert cross_set["tail_rudder_reversals_per_min"] <= 2.0
