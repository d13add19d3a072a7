"""The IMM target tracker: consistency (NEES), restarts, coasting, and one fix per sweep."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from benchmarks.bench_tracker import Score, run_one
from drivers.messages import TargetObservation
from drivers.radar import encode_tll, encode_ttm
from drivers.targets import TargetDecoder
from mpc.tracker import ImmTracker, Measurement, TargetFeed, TrackerParams, track_timeout_s
from mpc.types import TRACKERS
from sitl.scenario import Scenario, load_scenario

SEEDS = 8


def _straight_radar() -> Scenario:
    """The straight scenario's target seen by paper-square's radar."""
    sc = load_scenario("straight")
    return dataclasses.replace(sc, target_source=load_scenario("paper-square").target_source)


@pytest.mark.parametrize("name", ["zigzag", "paper-square", "u-turn"])
def test_nees_is_inside_its_95_percent_band(name: str) -> None:
    """Over 8 seeds, the run's NEES of [x, y, v_n, v_e] lies in the 95% band of 4-dof NEES
    averaged over 8 runs (chi-square 32 dof / 8): the covariance the controller gets is
    neither optimistic nor pessimistic on tracks that turn (a ±3°/s zig-zag, the paper's
    square, a 180° turn)."""
    sc = load_scenario(name)
    old, imm = Score(), Score()
    for seed in range(SEEDS):
        run_one(sc, seed, old, imm, forecasts=False)
    mean, lo, hi, _ = imm.nees_summary()
    assert lo == pytest.approx(chi2.ppf(0.025, 4 * SEEDS) / SEEDS)
    assert lo <= mean <= hi, f"{name}: NEES {mean:.2f} outside [{lo:.2f}, {hi:.2f}]"
    assert imm.restarts == 0 and imm.lost_s == 0.0


@pytest.mark.parametrize("name", ["straight-radar", "straight"])
def test_nees_on_a_straight_track_is_never_optimistic(name: str) -> None:
    """On a perfectly straight track (radar, AIS) the NEES is under the band's top (the
    covariance is never optimistic) but, as the turn model's share and the manoeuvre noise
    the target never uses stay in the covariance, about half of 4: a known pessimism
    (docs/navigation.md), held here at no worse than 1.5."""
    sc = _straight_radar() if name == "straight-radar" else load_scenario(name)
    old, imm = Score(), Score()
    for seed in range(SEEDS):
        run_one(sc, seed, old, imm, forecasts=False)
    mean, _lo, hi, _ = imm.nees_summary()
    assert 1.5 <= mean <= hi, f"{name}: NEES {mean:.2f}"
    assert imm.restarts == 0 and imm.lost_s == 0.0


def test_dropouts_coast_and_never_restart_to_zero_speed() -> None:
    """A 0.2 Hz, 10 m radar losing the target for 30 s in turns: no restart, no made-up
    stop, no loss outside the dropouts."""
    sc = load_scenario("radar-sparse")
    old, imm = Score(), Score()
    for seed in range(3):
        run_one(sc, seed, old, imm, forecasts=False)
    assert imm.zero_speed_restarts == 0
    assert imm.restarts == 0
    assert imm.lost_s == 0.0


def _polar(t: float, x: float, y: float, sigma_r: float = 3.0) -> Measurement:
    return Measurement(t, range_m=math.hypot(x, y), bearing_rad=math.atan2(y, x),
                       range_std_m=sigma_r, bearing_std_rad=math.radians(0.3))


def test_a_fix_without_velocity_makes_no_track_until_the_second() -> None:
    """A radar fix alone says nothing of speed: no track (not a zero-speed one) until a
    second fix gives the velocity."""
    tr = ImmTracker()
    assert tr.update(_polar(0.0, 400.0, 0.0))
    assert tr.estimate(0.0) is None
    assert tr.update(_polar(2.5, 417.5, 0.0))
    est = tr.estimate(2.5)
    assert est is not None and est.x[2] == pytest.approx(7.0, abs=2.5)


def test_coasting_grows_the_covariance_and_says_so() -> None:
    """Between fixes the track is the prediction; past 1.5 report intervals it is coasting,
    with a covariance growing with the silence, and its speed kept."""
    tr = ImmTracker()
    for k in range(20):
        tr.update(_polar(2.5 * k, 400.0 + 17.5 * k, 0.0))
    t_last = 2.5 * 19
    fresh = tr.estimate(t_last + 1.0)
    late = tr.estimate(t_last + 20.0)
    assert fresh is not None and late is not None
    assert not fresh.coasting and late.coasting
    assert np.trace(late.cov[:2, :2]) > 4.0 * np.trace(fresh.cov[:2, :2])
    assert late.speed_mps == pytest.approx(7.0, abs=0.3)


def test_a_jump_is_gated_and_a_persistent_one_restarts_on_the_last_velocity() -> None:
    """One fix 200 m off is refused; fixes that stay there restart the track, keeping the
    speed it had (never 0)."""
    tr = ImmTracker(TrackerParams(misses_before_restart=3))
    for k in range(20):
        tr.update(_polar(2.5 * k, 400.0 + 17.5 * k, 0.0))
    assert not tr.update(_polar(50.0, 400.0 + 17.5 * 20, 200.0))
    assert tr.counts.gated == 1
    for k in range(21, 23):
        tr.update(_polar(2.5 * k, 400.0 + 17.5 * k, 200.0))
    assert tr.counts.restarts == 1
    est = tr.estimate(2.5 * 22)
    assert est is not None and est.x[1] == pytest.approx(200.0, abs=10.0)
    assert math.hypot(est.x[2], est.x[3]) == pytest.approx(7.0, abs=0.5)


def test_gate_is_the_documented_chi_square_quantile() -> None:
    """The gate passes 99.99% of true fixes: chi-square(2) at 0.9999 = 18.4."""
    assert TrackerParams().gate_nis == pytest.approx(18.42, abs=0.01)


@pytest.mark.parametrize("tracker", TRACKERS)
def test_ttm_and_tll_of_one_sweep_are_one_observation(tracker: str) -> None:
    """A radar's sweep sent as TTM + TLL (one timestamp) is one fix for either tracker."""
    dec = TargetDecoder("radar")
    feed = TargetFeed("radar", period_s=2.5, tracker=tracker)
    to_ned = lambda lat, lon: ((lat - 50.0) * 111_000.0, (lon + 1.0) * 70_000.0)  # noqa: E731
    taken = 0
    for k in range(4):
        t = 2.5 * k
        data = (encode_ttm(target_number=1, range_m=400.0 + 17.5 * k, bearing_rad=0.0,
                           sog_mps=7.0, cog_rad=0.0, name="T", fix_time_s=t)
                + encode_tll(target_number=1, lat_deg=50.0 + (400.0 + 17.5 * k) / 111_000.0,
                             lon_deg=-1.0, name="T", fix_time_s=t))
        obs = dec.feed(data, t)
        assert len(obs) == 2 and all(isinstance(o, TargetObservation) for o in obs)
        taken += sum(feed.update(o, (0.0, 0.0), to_ned) for o in obs)
    assert taken == 4 and feed.duplicates == 4
    assert feed.tracker.counts.accepted == 4


def test_track_timeout_is_at_least_three_report_periods() -> None:
    """A 0.2 Hz radar's track is lost after 15 s, not FS_TGT_TMO's 10 s."""
    assert track_timeout_s(5.0, 10.0) == 15.0
    assert track_timeout_s(1.0, 10.0) == 10.0


def test_after_a_dropout_in_a_turn_the_first_fix_is_a_turn_not_a_faster_target() -> None:
    """radar-sparse's 30 s dropouts hide most of a 2°/s turn: the first fix after each is
    ~140 m off the straight-line coast. The known-rate turn models explain it by the turn,
    so the speed reported at that fix stays within 2.5 m/s of the target's 7 m/s (one 10 m
    range fix cannot pin the speed closer; measured: at most 2.0 off on seeds 0-3), where a
    CV + estimated-ω IMM read it as a faster target (11.8-14.1 m/s)."""
    from benchmarks.bench_tracker import _dropouts, _measurement, _own_xy
    from mpc.tracker import SourceNoise
    from sitl.target import TargetSensor, TargetTrajectory

    sc = load_scenario("radar-sparse")
    spec = sc.target_source
    traj = TargetTrajectory(sc.target, sc.duration_s + 60.0)
    drops = _dropouts(sc)
    noise = SourceNoise.for_source("radar", range_std_m=spec.range_sigma_m,
                                   bearing_std_rad=spec.bearing_sigma_rad)
    for seed in range(3):
        sensor = TargetSensor(spec, traj, np.random.default_rng(seed))
        tr = ImmTracker()
        checked = 0
        for t_int in range(int(sc.duration_s) + 1):
            for t_fix in sensor.due(float(t_int)):
                if any(a <= t_fix < b for a, b in drops):
                    continue
                ox, oy = _own_xy(traj, t_fix, sc.start.range_m)
                assert tr.update(_measurement(sensor.observe(t_fix, ox, oy), spec, noise,
                                              ox, oy))
                if any(b <= t_fix < b + 1.0 for _a, b in drops):
                    est = tr.estimate(t_fix)
                    assert est is not None
                    assert est.speed_mps == pytest.approx(traj.state(t_fix).speed_mps, abs=2.5)
                    checked += 1
        assert checked == len(drops) and tr.counts.restarts == 0


def _radar_track(accel_mps2: float, seconds: float) -> TargetFeed:
    """An IMM feed of a 0.4 Hz radar on a target running north from 7 m/s at a constant
    along-track acceleration (own ship still at the origin; noise-free fixes)."""
    feed = TargetFeed("radar", period_s=2.5, tracker="imm")
    for k in range(int(seconds / 2.5) + 1):
        t = 2.5 * k
        north = 400.0 + 7.0 * t + 0.5 * accel_mps2 * t * t
        feed.update(TargetObservation(t=t, source="radar", target_id="1", range_m=north,
                                      bearing_rad=0.0), (0.0, 0.0), None)
    return feed


def test_the_imm_track_reports_a_slowing_target_s_speed_rate() -> None:
    """The IMM's models carry no along-track acceleration; its track's speed rate is the
    slope of its speed over the last fixes, so a target slowing at 0.05 m/s² is forecast to
    slow (Eq. 4), not at a constant speed, and a steady one is not."""
    slowing = _radar_track(-0.05, 80.0).track(80.0)
    steady = _radar_track(0.0, 80.0).track(80.0)
    assert slowing is not None and steady is not None
    assert slowing.speed_rate_mps2 == pytest.approx(-0.05, abs=0.02)
    assert abs(steady.speed_rate_mps2) < 0.005


def test_the_benchmarks_truth_forecasts_follow_the_true_path() -> None:
    """bench_tracker --bound's yardsticks are exact where their assumption holds: truth-ct
    (the true state and turn rate at the report) lands on the target inside a steady turn,
    truth-cv (straight on) on a straight leg, and truth-cv misses the turn by its sagitta."""
    from benchmarks.bench_tracker import _truth_forecast
    from sitl.target import TargetTrajectory

    sc = load_scenario("radar-sparse")  # a 2°/s turn at 7 m/s from 100 s to 145 s
    traj = TargetTrajectory(sc.target, sc.duration_s)
    ct = _truth_forecast(traj, 105.0, 110.0, 30, turn=True)
    for k in (0, 10, 30):  # 110-140 s: still in the turn
        truth = traj.state(110.0 + k)
        assert math.hypot(ct.x_m[k] - truth.x_m, ct.y_m[k] - truth.y_m) < 0.5
    cv = _truth_forecast(traj, 20.0, 25.0, 30, turn=False)
    truth = traj.state(55.0)
    assert math.hypot(cv.x_m[30] - truth.x_m, cv.y_m[30] - truth.y_m) < 0.5
    cv_turn = _truth_forecast(traj, 105.0, 110.0, 30, turn=False)
    truth = traj.state(140.0)
    assert math.hypot(cv_turn.x_m[30] - truth.x_m, cv_turn.y_m[30] - truth.y_m) > 100.0
