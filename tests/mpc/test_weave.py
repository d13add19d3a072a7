"""The weave forecaster: a zig-zag or a sine is forecast along its swing, nothing else is."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mpc.tracker import SourceNoise, TargetFeed
from mpc.types import TargetForecast
from mpc.weave import WeaveForecaster, WeaveParams
from sitl.scenario import load_scenario
from sitl.target import TargetTrajectory

SPEED_MPS = 7.0
PERIOD_S = 50.0
"""Inside what a 120 s history tells (two periods: up to 60 s)."""


def _history(course, t_end_s: float = 150.0, dt_s: float = 2.5, noise_deg: float = 1.0,
             seed: int = 1) -> tuple[WeaveForecaster, float]:
    rng = np.random.default_rng(seed)
    w = WeaveForecaster()
    t = 0.0
    for t in np.arange(0.0, t_end_s + 1e-9, dt_s):
        w.observe(float(t), course(float(t)) + math.radians(noise_deg) * rng.standard_normal())
    return w, float(t)


def _sine(t: float) -> float:
    return math.radians(20.0) * math.sin(2.0 * math.pi * t / PERIOD_S)


def _straight_forecast(t0: float, course: float, n: int = 30) -> TargetForecast:
    s = np.arange(n + 1) * SPEED_MPS
    return TargetForecast(t0, 1.0, s * math.cos(course), s * math.sin(course),
                          np.zeros((n + 1, 2, 2)))


def test_a_weaving_course_is_fitted_with_its_period_and_swing() -> None:
    w, t = _history(_sine)
    fit = w.fit(t)
    assert fit is not None
    assert fit.period_s == pytest.approx(PERIOD_S, rel=0.05)
    assert math.degrees(fit.amplitude_rad) == pytest.approx(20.0, rel=0.15)


@pytest.mark.parametrize("course", [
    lambda t: 0.3,  # straight
    lambda t: math.radians(2.0) * t,  # a steady turn
    lambda t: math.radians(min(max(t - 60.0, 0.0) * 2.0, 90.0)),  # one 90° alteration
    # a leg of a square path: 90° to one side, held, and back (paper-square's pattern)
    lambda t: math.radians(min(max(t - 30.0, 0.0) * 2.0, 90.0)
                           - min(max(t - 125.0, 0.0) * 2.0, 90.0)),
], ids=["straight", "steady-turn", "one-alteration", "square-leg"])
def test_no_weave_is_seen_where_the_course_does_not_swing(course) -> None:
    w, t = _history(course)
    assert w.fit(t) is None
    fc = _straight_forecast(t, course(t))
    assert w.apply(fc, course(t)) is fc  # the filter's forecast stands as it is


def test_too_short_a_history_makes_no_fit() -> None:
    w, t = _history(_sine, t_end_s=90.0)  # under two periods of the 50 s swing
    fit = w.fit(t)
    assert fit is None or fit.period_s <= 45.0


def test_the_forecast_follows_the_swing_and_keeps_the_step_lengths() -> None:
    w, t = _history(_sine, noise_deg=0.5)
    chi_now = _sine(t)
    fc = w.apply(_straight_forecast(t, chi_now), chi_now)
    steps = np.hypot(np.diff(fc.x_m), np.diff(fc.y_m))
    np.testing.assert_allclose(steps, SPEED_MPS, rtol=1e-12)
    # The true path ahead, integrated finely, against the weave's and the straight forecast.
    s = np.arange(0.0, 30.0 + 1e-9, 0.01)
    chi = np.array([_sine(t + v) for v in s])
    x = np.concatenate([[0.0], np.cumsum(SPEED_MPS * np.cos(chi[1:]) * 0.01)])
    y = np.concatenate([[0.0], np.cumsum(SPEED_MPS * np.sin(chi[1:]) * 0.01)])
    truth = np.column_stack([x[::100], y[::100]])
    err_weave = np.hypot(fc.x_m - truth[:, 0], fc.y_m - truth[:, 1])
    straight = _straight_forecast(t, chi_now)
    err_straight = np.hypot(straight.x_m - truth[:, 0], straight.y_m - truth[:, 1])
    assert err_weave[10] < 0.3 * err_straight[10]
    assert err_weave[30] < 0.3 * err_straight[30]


def test_the_history_unwraps_across_north_and_clears_when_time_goes_back() -> None:
    w = WeaveForecaster()
    for t in np.arange(0.0, 150.0 + 1e-9, 2.5):  # a weave about north: 350° ... 10°
        w.observe(float(t), _sine(float(t)) % (2.0 * math.pi))
    fit = w.fit(150.0)
    assert fit is not None and math.degrees(fit.amplitude_rad) == pytest.approx(20.0, rel=0.1)
    w.observe(10.0, 0.0)  # a restarted source: the old history is not this one's
    assert w.fit(10.0) is None


def test_bad_parameters_are_refused_with_the_name() -> None:
    with pytest.raises(ValueError, match="min_r2"):
        WeaveParams(min_r2=1.5)
    with pytest.raises(ValueError, match="window_s"):
        WeaveParams(window_s=0.0)


def test_a_feed_with_the_weave_forecasts_a_zig_zag_closer_and_tracks_it_the_same() -> None:
    """Radar reports of the zig-zag scenario's target into two IMM feeds, with and without
    the weave: the track is the same; the weave's 10 s forecast is closer to the truth."""
    sc = load_scenario("zigzag")
    traj = TargetTrajectory(sc.target, 700.0)
    rng = np.random.default_rng(3)
    noise = SourceNoise.for_source("radar", range_std_m=10.0)
    plain = TargetFeed("radar", noise, period_s=2.5, tracker="imm")
    woven = TargetFeed("radar", noise, period_s=2.5, tracker="imm", weave=True)
    err_plain, err_woven = [], []
    for k in range(240):  # 600 s of sweeps
        t = 2.5 * k
        st = traj.state(t)
        own = traj.state(t - 450.0 / SPEED_MPS)
        dx, dy = st.x_m - own.x_m, st.y_m - own.y_m
        report = SimpleNamespace(t=t, lat_deg=None, lon_deg=None, sog_mps=None, cog_rad=None,
                                 range_m=math.hypot(dx, dy) + 10.0 * rng.standard_normal(),
                                 bearing_rad=math.atan2(dy, dx)
                                 + math.radians(0.5) * rng.standard_normal())
        for feed in (plain, woven):
            feed.update(report, (own.x_m, own.y_m))
        if t < 200.0:
            continue
        a, b = plain.track(t), woven.track(t)
        assert a is not None and b is not None
        assert (a.x_m, a.y_m, a.course_rad, a.speed_mps) == (b.x_m, b.y_m, b.course_rad,
                                                             b.speed_mps)
        ahead = traj.state(t + 10.0)
        err_plain.append(math.hypot(a.forecast.x_m[10] - ahead.x_m,
                                    a.forecast.y_m[10] - ahead.y_m))
        err_woven.append(math.hypot(b.forecast.x_m[10] - ahead.x_m,
                                    b.forecast.y_m[10] - ahead.y_m))
    assert woven.weave is not None and woven.weave.fits > 0
    rms = lambda e: math.sqrt(np.mean(np.square(e)))  # noqa: E731
    assert rms(err_woven) < 0.85 * rms(err_plain)


def test_a_slow_source_cannot_make_a_weave_of_one_alteration() -> None:
    """AIS at 10 s gives a dozen courses in the window: four coefficients would fit a turn
    there as well as a swing (standard/ais-slow went from 100% to 124% of the PID's range
    RMS before this rule), so no period is tried that it samples fewer than 8 times."""
    turn = lambda t: math.radians(min(max(t - 40.0, 0.0) * 2.0, 90.0))  # noqa: E731
    w, t = _history(turn, dt_s=10.0, noise_deg=0.5)
    assert w.fit(t) is None
    w, t = _history(_sine, dt_s=10.0, noise_deg=0.5)  # five samples a period: not resolved
    assert w.fit(t) is None
