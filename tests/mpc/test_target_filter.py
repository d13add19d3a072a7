"""Target filter and Eq. 4 prediction: noisy fixes give a steady track and a steady forecast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc.target_filter import TargetFilter, TargetFilterParams, predict_target
from mpc.types import TargetTrack


def _turning_target(t: np.ndarray, speed: float, turn_rate: float) -> tuple[np.ndarray, ...]:
    """Truth of a target on a constant-rate turn starting north at the origin."""
    if turn_rate == 0.0:
        return speed * t, np.zeros_like(t), np.zeros_like(t)
    course = turn_rate * t
    x = speed / turn_rate * np.sin(course)
    y = speed / turn_rate * (1.0 - np.cos(course))
    return x, y, course


def _run(noise_m: float, rate_hz: float, speed: float, turn_rate: float, seed: int = 1,
         duration_s: float = 300.0) -> list[tuple[float, TargetTrack]]:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    x, y, _ = _turning_target(t, speed, turn_rate)
    f = TargetFilter(TargetFilterParams(pos_std_m=noise_m))
    out = []
    for ti, xi, yi in zip(t, x, y, strict=True):
        f.update(float(ti), xi + rng.normal(0, noise_m), yi + rng.normal(0, noise_m))
        tr = f.track(float(ti))
        assert tr is not None
        out.append((float(ti), tr))
    return out


@pytest.mark.parametrize(
    ("source", "noise_m", "rate_hz"),
    [("rtk", 0.02, 5.0), ("ais", 10.0, 0.5), ("radar", 15.0, 0.4)],
)
def test_noise_does_not_make_the_forecast_jitter(source: str, noise_m: float,
                                                 rate_hz: float) -> None:
    """With RTK/AIS/radar-sized noise on a straight target, the 10 s forecast stays steady."""
    speed = 6.0
    track = _run(noise_m, rate_hz, speed, 0.0)
    settled = [tr for t, tr in track if t > 120.0]
    turn = np.array([tr.turn_rate_rad_s for tr in settled])
    ends = []
    for tr in settled:
        pred = predict_target(tr, 10, 1.0)
        truth_x = tr.t_s * speed + 10.0 * speed
        ends.append(math.hypot(pred.x_m[-1] - truth_x, pred.y_m[-1]))
    # Turn-rate jitter under 0.1°/s even for radar noise; raw differences give several °/s.
    assert np.degrees(np.std(turn)) < 0.1
    # The point 10 s ahead stays within two fix-noise sigmas of the truth (1.5 m for RTK).
    assert np.percentile(ends, 95) < max(2.0 * noise_m, 1.5)
    assert np.mean(np.abs([tr.speed_mps - speed for tr in settled])) < 0.5


def test_raw_differences_would_jitter() -> None:
    """The case the filter exists for: course from raw AIS-noise differences is useless."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 100.0, 2.0)
    x = 6.0 * t + rng.normal(0, 10.0, t.size)
    y = rng.normal(0, 10.0, t.size)
    course = np.arctan2(np.diff(y), np.diff(x))
    raw_turn = np.diff(course) / 2.0
    assert np.degrees(np.std(raw_turn)) > 5.0


def test_turn_rate_is_estimated() -> None:
    """On a steady 1°/s turn with RTK noise the filter finds the turn rate (±10%) and speed."""
    track = _run(0.02, 5.0, 5.0, math.radians(1.0), duration_s=300.0)
    tr = track[-1][1]
    assert math.degrees(tr.turn_rate_rad_s) == pytest.approx(1.0, abs=0.1)
    assert tr.speed_mps == pytest.approx(5.0, abs=0.05)


def test_stopped_target_holds_course() -> None:
    """A stopped target keeps its last course and reports no turn, so the zone does not spin."""
    f = TargetFilter(TargetFilterParams(pos_std_m=0.02))
    rng = np.random.default_rng(0)
    for i in range(300):
        t = i * 0.2
        x = 2.0 * t if t < 30 else 60.0
        f.update(t, x + rng.normal(0, 0.02), rng.normal(0, 0.02))
    courses = []
    for i in range(300, 900):
        t = i * 0.2
        f.update(t, 60.0 + rng.normal(0, 0.02), rng.normal(0, 0.02))
        tr = f.track(t)
        assert tr is not None
        if t > 100:
            courses.append(tr.course_rad)
            assert tr.turn_rate_rad_s == 0.0
    assert np.ptp(courses) < 1e-9
    assert abs(courses[0]) < math.radians(5.0)


def test_outlier_fix_is_gated_then_reset() -> None:
    """A single wild fix (a bad AIS report) is refused; a real jump is accepted after a few."""
    f = TargetFilter(TargetFilterParams(pos_std_m=1.0, gate_misses_before_reset=3))
    for i in range(60):
        f.update(float(i), 5.0 * i, 0.0)
    assert not f.update(60.0, 300.0 + 2000.0, 0.0)
    assert f.rejected == 1
    tr = f.track(60.0)
    assert tr is not None and abs(tr.x_m - 300.0) < 5.0
    for i in range(61, 64):
        f.update(float(i), 5000.0, 0.0)
    assert f.resets == 1
    tr = f.track(63.0)
    assert tr is not None and abs(tr.x_m - 5000.0) < 5.0


def test_bad_fixes_refused() -> None:
    """Non-finite values and out-of-order times never reach the state."""
    f = TargetFilter()
    assert f.update(0.0, 0.0, 0.0)
    assert not f.update(1.0, math.nan, 0.0)
    assert not f.update(1.0, 0.0, math.inf)
    assert f.update(2.0, 1.0, 0.0)
    assert not f.update(1.5, 1.0, 0.0)
    assert f.rejected == 3


def test_prediction_is_eq4() -> None:
    """Constant speed-rate, constant turn-rate prediction, scaled by T_c (Eq. 4 corrected)."""
    tr = TargetTrack(0.0, 0.0, 0.0, 0.0, 5.0, 0.1, math.radians(2.0))
    p = predict_target(tr, 3, 2.0)
    assert p.x_m[1] == pytest.approx(10.0)
    assert p.speed_mps[1] == pytest.approx(5.2)
    assert p.course_rad[3] == pytest.approx(math.radians(12.0))
    assert p.x_m[2] == pytest.approx(10.0 + 5.2 * 2.0 * math.cos(math.radians(4.0)))


def test_forecast_is_the_prediction_recursion_unrolled() -> None:
    """The Singer forecast's positions and covariances are n predictions of dt each
    (x ← F x, P ← F P Fᵀ + Q), to rounding, and the forecast leaves the filter as it was."""
    from mpc.tracker import SingerTracker

    tracker = SingerTracker(TargetFilterParams(pos_std_m=5.0, vel_std_mps=0.3))
    f = tracker.filter
    for k, (x, y) in enumerate([(100.0, 50.0), (107.0, 52.5), (115.0, 55.5), (122.0, 59.0)]):
        f.update(2.5 * k, x, y, 3.0 if k == 0 else None, 1.0 if k == 0 else None)
    state_before = f.state_at(9.0)
    fc = tracker.forecast(9.0, 30, 1.0)
    assert fc is not None
    x, p = f.state_at(9.0)
    big_f, q = f.transition(1.0)
    for j in range(31):
        if j:
            x, p = big_f @ x, big_f @ p @ big_f.T + q
        assert fc.x_m[j] == pytest.approx(x[0], abs=1e-9)
        assert fc.y_m[j] == pytest.approx(x[1], abs=1e-9)
        np.testing.assert_allclose(fc.pos_cov[j], p[:2, :2], rtol=1e-12)
    after = f.state_at(9.0)
    np.testing.assert_array_equal(after[0], state_before[0])
    np.testing.assert_array_equal(after[1], state_before[1])
