"""The SITL plant: start state from the scenario, RK4 stepping, antenna lever arms, geodesy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc.integrate import rk4_step
from sitl.plant import DEFAULT_ORIGIN, Plant
from sitl.scenario import load_scenario
from sitl.target import TargetTrajectory


@pytest.fixture(scope="module")
def square_plant() -> Plant:
    """The paper-square plant at t = 0."""
    return Plant.from_scenario(load_scenario("paper-square"))


def test_starts_where_the_scenario_says(square_plant: Plant) -> None:
    """Own ship starts range_m astern of the target, at its course and speed, propeller steady."""
    sc = load_scenario("paper-square")
    tgt = TargetTrajectory(sc.target, 10.0).state(0.0)
    u, _, _, x, y, psi = square_plant.state
    assert math.hypot(tgt.x_m - x, tgt.y_m - y) == pytest.approx(sc.start.range_m)
    assert psi == pytest.approx(tgt.course_rad)
    assert u == pytest.approx(tgt.speed_mps)
    assert 0.0 < square_plant.n_rps <= square_plant.vessel.n_max_rps
    assert square_plant.origin == DEFAULT_ORIGIN


def test_step_is_rk4_with_the_actual_actuators() -> None:
    """One plant step equals mpc.integrate.rk4_step with the plant's actual n and δ."""
    plant = Plant.from_scenario(load_scenario("paper-square"))
    plant.delta_rad = math.radians(10.0)
    want = rk4_step(plant.state, plant.n_rps, plant.delta_rad, 0.1, plant.vessel, plant.env)
    plant.step(0.1)
    assert np.allclose(plant.state, want)
    assert plant.t_s == pytest.approx(0.1)


def test_antenna_lever_arm_and_rotation() -> None:
    """An antenna 10 m forward, heading east, yawing: position R(ψ)a, velocity v + ω × a."""
    from mpc.vessel import load_vessel

    plant = Plant(load_vessel("dtmb5415"), state0=(5.0, 0.0, 0.1, 100.0, 200.0, math.pi / 2))
    x, y, vn, ve = plant.antenna_ned((10.0, 2.0))
    assert (x, y) == pytest.approx((100.0 - 2.0, 200.0 + 10.0))
    # body velocity of the antenna: u - r·a_y = 4.8, v + r·a_x = 1.0 → NED at ψ = 90°
    assert (vn, ve) == pytest.approx((-1.0, 4.8))


def test_state_is_carried_between_steps() -> None:
    """state_at extrapolates position and heading along velocity and yaw rate."""
    from mpc.vessel import load_vessel

    plant = Plant(load_vessel("dtmb5415"), state0=(2.0, 0.0, 0.01, 0.0, 0.0, 0.0))
    _, _, _, x, y, psi = plant.state_at(0.5)
    assert (x, y, psi) == pytest.approx((1.0, 0.0, 0.005))


def test_geodesy_round_trip(square_plant: Plant) -> None:
    """NED → lat/lon → NED returns the point (pymap3d), and 111 km of latitude per degree."""
    lat, lon, alt = square_plant.to_geodetic(1234.5, -678.9)
    n, e, _ = square_plant.from_geodetic(lat, lon, alt)
    assert (n, e) == pytest.approx((1234.5, -678.9), abs=1e-6)
    lat1, _, _ = square_plant.to_geodetic(1000.0, 0.0)
    assert (lat1 - DEFAULT_ORIGIN[0]) * 111_200.0 == pytest.approx(1000.0, rel=0.01)
