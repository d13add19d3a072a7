"""MMG model: signs, scalar/batch equality, low-speed guards and physics sanity."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mpc.environment import Environment, wind_force
from mpc.integrate import simulate
from mpc.mmg import derivatives, forces, propeller_thrust_torque
from mpc.vessel import load_vessel
from sitl.manoeuvre import approach_n_rps

L7 = load_vessel("kvlcc2_l7")
D5415 = load_vessel("dtmb5415")


def _straight(v: float) -> np.ndarray:
    return np.array([v, 0.0, 0.0, 0.0, 0.0, 0.0])


def test_positive_rudder_turns_to_starboard() -> None:
    """Positive δ gives a port rudder force, a positive yaw moment and r > 0."""
    _, y, n = forces(1.179, 0.0, 0.0, 11.0, math.radians(20), L7)
    assert y < 0.0 < n
    d = derivatives(_straight(1.179), 11.0, math.radians(20), L7)
    assert d[2] > 0.0
    tr = simulate(_straight(1.179), 0.05, 20.0, L7, command=(11.0, math.radians(20)))
    assert tr.states[-1, 5] > math.radians(5)  # heading increased: a starboard turn
    assert tr.states[-1, 4] > 0.0  # and the ship moved east of its northward track


@pytest.mark.parametrize("vessel", [L7, D5415], ids=["kvlcc2_l7", "dtmb5415"])
def test_scalar_and_batch_give_identical_numbers(vessel) -> None:
    """The float path and the numpy path of the one force model agree to round-off."""
    rng = np.random.default_rng(7)
    U = vessel.service_speed_mps
    batch = np.column_stack([
        rng.uniform(0.0, 1.3 * U, 64), rng.uniform(-0.3 * U, 0.3 * U, 64),
        rng.uniform(-0.5, 0.5, 64) * U / vessel.lpp_m, rng.normal(0, 100, 64),
        rng.normal(0, 100, 64), rng.uniform(-math.pi, math.pi, 64),
    ])
    batch[0, :3] = 0.0  # at rest
    n = rng.uniform(0.0, vessel.n_max_rps, 64)
    n[1] = 0.0  # propeller stopped
    delta = rng.uniform(-vessel.rudder_max_rad, vessel.rudder_max_rad, 64)
    env = Environment(wind_speed_mps=12.0, wind_from_rad=0.7, current_speed_mps=0.3 * U,
                      current_to_rad=2.0)
    for e in (Environment(), env):
        out = derivatives(batch, n, delta, vessel, e)
        for k in range(batch.shape[0]):
            one = derivatives(batch[k], n[k], delta[k], vessel, e)
            np.testing.assert_allclose(out[k], one, rtol=1e-12, atol=1e-15)


def test_batch_shape_is_checked() -> None:
    """A state that is neither (6,) nor (B, 6) is refused."""
    with pytest.raises(ValueError, match="shape"):
        derivatives(np.zeros((3, 5)), 1.0, 0.0, L7)


def test_propeller_stopped_and_hull_at_rest_are_finite() -> None:
    """n = 0 and U = 0 never divide by zero; at rest with n = 0 nothing moves."""
    d = derivatives(np.zeros(6), 0.0, 0.3, L7)
    np.testing.assert_array_equal(d, np.zeros(6))
    d = derivatives(np.array([0.0, 0.0, 0.05, 0, 0, 0]), 0.0, 0.0, L7)  # pure rotation
    assert np.all(np.isfinite(d)) and d[2] < 0.0  # yaw is damped
    thrust, _ = propeller_thrust_torque(1.179, 0.0, 0.0, 0.0, L7)
    assert thrust == 0.0


def test_thrust_rises_with_n_no_trap_at_zero() -> None:
    """K_T is clamped to its valid range, so thrust never falls as n rises from 0."""
    n = np.linspace(0.0, L7.n_max_rps, 301)
    thrust, torque = propeller_thrust_torque(np.full_like(n, 1.179), np.zeros_like(n),
                                             np.zeros_like(n), n, L7)
    assert torque is None  # KVLCC2 file has no K_Q fit
    assert np.all(np.diff(thrust) >= 0.0) and thrust[0] == 0.0
    t5, q5 = propeller_thrust_torque(9.26, 0.0, 0.0, 1.5, D5415)
    assert t5 > 0.0 and q5 is not None and q5 > 0.0


def test_zero_rudder_in_calm_water_keeps_heading() -> None:
    """A straight run with δ = 0 in calm water never leaves its heading or track."""
    n0 = approach_n_rps(L7, 1.179)
    tr = simulate(_straight(1.179), 0.1, 300.0, L7, command=(n0, 0.0))
    assert np.max(np.abs(tr.states[:, [1, 2, 4, 5]])) < 1e-12
    assert tr.states[-1, 0] == pytest.approx(1.179, abs=1e-6)


def test_steady_speed_rises_with_n() -> None:
    """From the same start, a straight run settles at a speed that increases with n."""
    finals = []
    for frac in (0.4, 0.6, 0.8, 1.0):
        tr = simulate(_straight(0.6), 0.1, 600.0, L7, command=(frac * L7.n_max_rps, 0.0))
        u_end = tr.states[-1, 0]
        du = derivatives(tr.states[-1], frac * L7.n_max_rps, 0.0, L7)[0]
        assert abs(du) < 1e-4  # settled
        finals.append(u_end)
    assert all(b > a for a, b in itertools.pairwise(finals))


@pytest.mark.parametrize("current_to_deg", [0.0, 90.0, 225.0])
def test_current_carries_a_drifting_hull(current_to_deg: float) -> None:
    """With the propeller stopped, a hull at rest is carried along with the current."""
    c = 0.3
    env = Environment(current_speed_mps=c, current_to_rad=math.radians(current_to_deg))
    tr = simulate(np.zeros(6), 0.2, 1500.0, L7, env, command=(0.0, 0.0))
    u, v, _, x, y, psi = tr.states[-1]
    vn = u * math.cos(psi) - v * math.sin(psi)
    ve = u * math.sin(psi) + v * math.cos(psi)
    cn, ce = env.current_ne_mps()
    # Quadratic hull drag: the relative speed decays like 1/t, so "with the water" is 25 %.
    assert math.hypot(vn - cn, ve - ce) < 0.25 * c
    direction = math.degrees(math.atan2(y, x)) % 360.0
    assert abs((direction - current_to_deg + 180.0) % 360.0 - 180.0) < 10.0


def test_head_wind_slows_the_ship() -> None:
    """At the same rev/s a wind from ahead lowers the steady speed; a following wind raises it."""
    n0 = approach_n_rps(D5415, D5415.service_speed_mps)
    speeds = {}
    for label, env in {"calm": Environment(),
                       "head": Environment(wind_speed_mps=20.0, wind_from_rad=0.0),
                       "following": Environment(wind_speed_mps=20.0, wind_from_rad=math.pi)
                       }.items():
        tr = simulate(_straight(D5415.service_speed_mps), 1.0, 1500.0, D5415, env,
                      command=(n0, 0.0))
        speeds[label] = tr.states[-1, 0]
    assert speeds["head"] < speeds["calm"] < speeds["following"]
    x_head, _, _ = wind_force(0.0, 0.0, 0.0, D5415, Environment(wind_speed_mps=20.0))
    assert x_head < 0.0


def test_beam_wind_pushes_to_leeward() -> None:
    """Wind from starboard pushes the ship to port (Y < 0), and from port to starboard."""
    _, y_stbd, _ = wind_force(0.0, 0.0, 0.0, L7, Environment(5.0, math.pi / 2))
    _, y_port, _ = wind_force(0.0, 0.0, 0.0, L7, Environment(5.0, -math.pi / 2))
    assert y_stbd < 0.0 < y_port
    assert y_stbd == pytest.approx(-y_port)


def test_environment_refuses_bad_values() -> None:
    """Negative or non-finite speeds are refused with the field name."""
    with pytest.raises(ValueError, match="wind_speed_mps"):
        Environment(wind_speed_mps=-1.0)
    with pytest.raises(ValueError, match="current_to_rad"):
        Environment(current_to_rad=math.nan)
