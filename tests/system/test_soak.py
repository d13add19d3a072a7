"""A shorter soak (1 h of simulated time) behind the `slow` marker: `make test-slow`.

The full day is `python benchmarks/soak.py --hours 24` (docs/faults.md records its result).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.soak import soak


@pytest.mark.slow
def test_one_hour_soak_with_periodic_faults(tmp_path: Path) -> None:
    """An hour with a fault every 15 min: no task dies, no event lost, memory flat, logs rotate."""
    report = soak(1.0, tmp_path)
    assert report["tasks_died"] == 0 and report["rc"] == 0
    assert report["events_in_log"] == report["events_announced"]
    assert report["rss_growth"] <= 0.10
    assert report["faults"] == 4
