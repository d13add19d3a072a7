"""Metric functions on hand-made series with known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mpc.guidance import Zone
from sitl.metrics import (
    METRIC_KEYS,
    compute_metrics,
    energy_kj,
    in_zone_fraction,
    is_wall_clock_key,
    metrics_deterministic,
    metrics_json,
    range_rms,
    reversals,
    settle_time,
    travel,
)

ZONE = Zone(d1_m=500.0, d2_m=300.0)


def test_settle_time_is_first_entry_into_the_band() -> None:
    """Settled at the first sample with |range − d_opt| ≤ 5% of (d1 − d2) = 10 m."""
    t = np.arange(0.0, 10.0, 1.0)
    rng = np.array([500, 480, 450, 420, 411, 410, 395, 380, 405, 400], dtype=float)
    assert settle_time(t, rng, np.full(10, 400.0), ZONE) == 5.0
    assert settle_time(t, np.full(10, 500.0), np.full(10, 400.0), ZONE) is None


def test_in_zone_fraction_counts_astern_annulus_only() -> None:
    """Inside means within [d2, d1] and astern of the target; here 2 of 4 samples."""
    own_x = np.array([-400.0, -200.0, 400.0, -350.0])  # target at origin heading north
    own_y = np.array([0.0, 0.0, 0.0, 100.0])
    zeros = np.zeros(4)
    assert in_zone_fraction(ZONE, own_x, own_y, zeros, zeros, zeros) == 0.5


def test_range_rms_and_travel() -> None:
    """RMS of a ±3 m square wave is 3 m; the travel of 0, 2, 1, 4 is 6."""
    assert range_rms(np.array([403.0, 397.0, 403.0, 397.0]), np.full(4, 400.0)) == 3.0
    assert travel([0.0, 2.0, 1.0, 4.0]) == 6.0
    assert travel([1.0]) == 0.0


def test_reversals_ignore_jitter_inside_the_deadband() -> None:
    """Swing up, down, up: two reversals; jitter below the deadband and pauses: none."""
    swing = np.concatenate([np.linspace(0, 10, 11), np.linspace(10, -10, 21),
                            np.linspace(-10, 5, 16)])
    assert reversals(swing, 0.5) == 2
    jitter = 0.2 * np.sin(np.arange(100.0))
    assert reversals(jitter, 0.5) == 0
    pause = np.array([0.0, 1.0, 2.0, 2.0, 2.0, 3.0, 4.0])
    assert reversals(pause, 0.5) == 0
    sampled_fine = np.repeat(swing, 10)  # the count does not depend on the sample rate
    assert reversals(sampled_fine, 0.5) == 2


def test_energy_is_integral_of_power() -> None:
    """1 MW for 10 s is 10 000 kJ (trapezoid rule is exact on a constant)."""
    t = np.linspace(0.0, 10.0, 101)
    assert math.isclose(energy_kj(t, np.full(101, 1.0e6)), 1.0e4)
    assert math.isclose(energy_kj(t, 1.0e5 * t), 5.0e3)  # a ramp: ½·1e5·10² J


def _series(n: int = 101) -> dict[str, np.ndarray]:
    t = np.linspace(0.0, 100.0, n)
    rng = np.where(t < 20.0, 500.0 - 5.0 * t, 400.0 + 2.0 * np.sin(t))
    return {
        "t_s": t, "x_m": -rng, "y_m": np.zeros(n), "tgt_x_m": np.zeros(n),
        "tgt_y_m": np.zeros(n), "tgt_course_rad": np.zeros(n), "range_m": rng,
        "d_opt_m": np.full(n, 400.0),
        "delta_rad": np.radians(np.where(t < 50.0, 0.0, 5.0)),
        "n_rps": np.linspace(1.0, 2.0, n), "shaft_power_w": np.full(n, 2.0e6),
    }


def test_compute_metrics_values_and_key_order() -> None:
    """The metrics dict has the documented keys in order and the expected values."""
    m = compute_metrics(_series(), ZONE, step_ms=[1.0, 2.0, 3.0], wall_s=0.5)
    assert tuple(m) == METRIC_KEYS
    assert m["settle_s"] == 18.0  # 500 − 5t ≤ 410 first at t = 18
    assert m["in_zone_fraction"] == 1.0
    assert m["range_min_m"] == pytest.approx(398.0, abs=0.01)
    assert m["rudder_travel_deg"] == 5.0 and m["rudder_reversals"] == 0
    assert m["prop_travel_rps"] == 1.0
    assert m["prop_energy_kj"] == 2.0e5
    assert m["sim_s"] == 100.0 and m["step_ms_median"] == 2.0 and m["wall_s"] == 0.5
    json.loads(metrics_json(m))


def test_unsettled_run_has_null_settle_metrics() -> None:
    """A run that never settles reports None for the after-settling metrics."""
    s = _series()
    s["range_m"] = np.full(101, 480.0)
    m = compute_metrics(s, ZONE)
    assert m["settle_s"] is None and m["in_zone_fraction"] is None and m["range_rms_m"] is None
    assert m["step_ms_median"] is None
    assert "null" in metrics_json(m)


def test_deterministic_view_drops_wall_clock_keys() -> None:
    """metrics_deterministic drops exactly the wall-clock keys (*_ms*, wall_s)."""
    m = compute_metrics(_series(), ZONE, step_ms=[1.0], wall_s=1.0)
    d = metrics_deterministic(m)
    assert set(m) - set(d) == {"step_ms_median", "step_ms_p99", "wall_s"}
    assert all(not is_wall_clock_key(k) for k in d)


def test_rounding_makes_values_stable() -> None:
    """Values are rounded, so tiny float differences do not change the JSON."""
    s = _series()
    s["range_m"] = s["range_m"] + 0.3  # away from the settle band's edge
    s2 = dict(s)
    s2["range_m"] = s["range_m"] * (1.0 + 1e-12)
    a = metrics_json(metrics_deterministic(compute_metrics(s, ZONE)))
    b = metrics_json(metrics_deterministic(compute_metrics(s2, ZONE)))
    assert a == b
