"""The target vessel's truth trajectory and its noisy observations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.scenario import LegSpec, SineSpec, TargetSourceSpec, TargetSpec, load_scenario
from sitl.target import TargetSensor, TargetTrajectory


def _legs(*legs: LegSpec, speed: float = 5.0, accel: float = 0.2) -> TargetSpec:
    return TargetSpec(track="legs", course_rad=0.0, speed_mps=speed, accel_mps2=accel,
                      legs=legs)


def test_straight_leg_is_constant_velocity() -> None:
    """On a straight leg the target moves v·t along its course."""
    traj = TargetTrajectory(_legs(LegSpec("straight", 100.0)), 100.0)
    s = traj.state(40.0)
    assert math.isclose(s.x_m, 200.0, abs_tol=1e-6) and abs(s.y_m) < 1e-9
    assert s.speed_mps == 5.0 and s.turn_rate_rad_s == 0.0


def test_turn_leg_turns_by_rate_times_duration() -> None:
    """A 45 s turn at 2°/s changes the course by 90° along a circle of radius v/r."""
    rate = math.radians(2.0)
    traj = TargetTrajectory(_legs(LegSpec("straight", 10.0), LegSpec("turn", 45.0,
                                                                      turn_rate_rad_s=rate),
                                  LegSpec("straight", 10.0)), 70.0)
    assert math.isclose(traj.state(55.0).course_rad, math.pi / 2, abs_tol=1e-9)
    assert math.isclose(traj.state(30.0).turn_rate_rad_s, rate)
    radius = 5.0 / rate
    end = traj.state(55.0)
    assert math.isclose(end.x_m, 50.0 + radius, rel_tol=1e-4)
    assert math.isclose(end.y_m, radius, rel_tol=1e-4)


def test_stop_leg_stops_then_resumes() -> None:
    """A stop leg slows at the target's accel to rest; the next leg regains its speed."""
    traj = TargetTrajectory(_legs(LegSpec("straight", 10.0), LegSpec("stop", 60.0, 0.0),
                                  LegSpec("straight", 60.0, speed_mps=5.0), accel=0.25), 130.0)
    assert math.isclose(traj.state(15.0).speed_mps, 5.0 - 0.25 * 5.0, abs_tol=1e-6)
    assert traj.state(40.0).speed_mps == 0.0
    x_stop = traj.state(40.0).x_m
    assert math.isclose(traj.state(69.0).x_m, x_stop)
    assert math.isclose(traj.state(120.0).speed_mps, 5.0)


def test_paper_square_snapshots_fall_on_turns_and_legs() -> None:
    """paper-square's 130, 210, 325 s are in turns and 500, 600 s on straight legs."""
    sc = load_scenario("paper-square")
    traj = TargetTrajectory(sc.target, sc.duration_s)
    turning = {t: traj.state(t).turn_rate_rad_s != 0.0 for t in sc.snapshot_times_s}
    assert turning == {130.0: True, 210.0: True, 325.0: True, 500.0: False, 600.0: False}
    # The square wave's mean course stays north: north legs, then east and west alternately.
    assert math.isclose(traj.state(270.0).course_rad, 0.0, abs_tol=1e-9)
    assert math.isclose(traj.state(170.0).course_rad, math.pi / 2, abs_tol=1e-9)
    assert math.isclose(traj.state(370.0).course_rad, -math.pi / 2, abs_tol=1e-9)


def test_sine_track_extremes_and_velocity() -> None:
    """The sinusoid peaks at t_peak and every half period; reported velocity matches motion."""
    spec = TargetSpec(track="sine", speed_mps=0.8, sine=SineSpec(2.0, 22.0, 24.0))
    traj = TargetTrajectory(spec, 90.0)
    lateral = [traj.state(t).y_m for t in (24.0, 35.0, 68.0)]
    assert lateral == pytest.approx([2.0, -2.0, 2.0], abs=1e-9)
    t = np.linspace(1.0, 80.0, 200)
    x, y, c, v, r, _ = traj.states(t)
    h = 1e-4
    x2, y2, c2, *_ = traj.states(t + h)
    assert np.allclose(np.hypot(x2 - x, y2 - y) / h, v, rtol=1e-3)
    assert np.allclose(np.arctan2(y2 - y, x2 - x), c, atol=1e-3)
    assert np.allclose((c2 - c) / h, r, atol=1e-3)


def test_sensor_rate_noise_and_determinism() -> None:
    """Fixes come at the source's rate, with its noise, the same for the same seed."""
    traj = TargetTrajectory(_legs(LegSpec("straight", 1000.0)), 1000.0)
    spec = TargetSourceSpec(kind="ais", rate_hz=0.5, position_sigma_m=4.0,
                            reports_velocity=True, velocity_sigma_mps=0.1)
    sensor = TargetSensor(spec, traj, np.random.default_rng(1))
    times = sensor.due(10.0)
    assert times == pytest.approx([0.0, 2.0, 4.0, 6.0, 8.0, 10.0])
    assert sensor.due(10.5) == []
    fixes = [sensor.observe(t, -400.0, 0.0) for t in np.arange(0.0, 1000.0, 2.0)]
    err = np.array([f.x_m - traj.state(f.t_s).x_m for f in fixes])
    assert 3.5 < float(np.std(err)) < 4.5
    assert all(f.vel_n_mps is not None for f in fixes)
    again = TargetSensor(spec, traj, np.random.default_rng(1)).observe(0.0, -400.0, 0.0)
    assert again == fixes[0]


def test_radar_noise_is_polar() -> None:
    """A radar's bearing error grows with range; it reports no velocity."""
    traj = TargetTrajectory(_legs(LegSpec("straight", 100.0), speed=0.0), 100.0)
    spec = TargetSourceSpec(kind="radar", rate_hz=1.0, bearing_sigma_rad=math.radians(1.0))
    sensor = TargetSensor(spec, traj, np.random.default_rng(2))
    near = np.array([sensor.observe(0.0, -100.0, 0.0).y_m for _ in range(400)])
    far = np.array([sensor.observe(0.0, -1000.0, 0.0).y_m for _ in range(400)])
    assert float(np.std(far)) > 5.0 * float(np.std(near))
    assert sensor.observe(0.0, -100.0, 0.0).vel_n_mps is None
