"""BOMPC in the evaluator: a smoke run (the acceptance itself is in tests/mpc/test_bompc.py)."""

from __future__ import annotations

import math

from sitl.evaluate import run_scenario


def test_bompc_runs_in_the_evaluator() -> None:
    """BOMPC (built lazily by name) closes the loop on a short paper-square run."""
    r = run_scenario("paper-square", "bompc", duration_s=20.0)
    assert r.controller == "bompc" and r.metrics["sim_s"] == 20.0
    # It engages at the first control step with a track: the radar's second sweep (2.5 s;
    # the first, at t = 0, comes before own ship's first fix), so 3 s to 19 s.
    assert r.step_ms.size == 17 and all(math.isfinite(x) for x in r.step_ms)
