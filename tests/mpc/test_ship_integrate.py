"""RK4 integrator, step check and actuator limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc.actuators import ActuatorState, step_actuators
from mpc.integrate import (
    IntegrationStepError,
    check_step,
    max_stable_step,
    rk4_step,
    simulate,
)
from mpc.mmg import derivatives
from mpc.vessel import load_vessel
from sitl.manoeuvre import approach_n_rps

L7 = load_vessel("kvlcc2_l7")


def test_rk4_scalar_and_batch_agree() -> None:
    """One RK4 step of a batch equals the same step taken ship by ship."""
    rng = np.random.default_rng(3)
    batch = np.column_stack([rng.uniform(0.5, 1.3, 16), rng.uniform(-0.1, 0.1, 16),
                             rng.uniform(-0.05, 0.05, 16), np.zeros(16), np.zeros(16),
                             rng.uniform(-3, 3, 16)])
    n = rng.uniform(0, 15, 16)
    d = rng.uniform(-0.6, 0.6, 16)
    out = rk4_step(batch, n, d, 0.5, L7)
    for k in range(16):
        np.testing.assert_allclose(out[k], rk4_step(batch[k], n[k], d[k], 0.5, L7),
                                   rtol=1e-12, atol=1e-14)


def test_rk4_is_fourth_order() -> None:
    """Halving dt cuts the one-interval error by about 2⁴ (against a fine reference)."""
    x0 = np.array([1.179, 0.0, 0.0, 0.0, 0.0, 0.0])

    def run(dt: float, t_end: float = 8.0) -> np.ndarray:
        x = x0.copy()
        for _ in range(round(t_end / dt)):
            x = rk4_step(x, 11.0, math.radians(35), dt, L7)
        return x

    ref = run(0.01)
    e1 = np.linalg.norm(run(1.0)[:3] - ref[:3])
    e2 = np.linalg.norm(run(0.5)[:3] - ref[:3])
    assert 10.0 < e1 / e2 < 24.0


def test_unstable_step_is_refused_and_the_limit_is_real() -> None:
    """check_step raises beyond the RK4 limit, and the limit separates decay from blow-up."""
    dt_max = max_stable_step(L7)
    check_step(L7, 0.1)
    check_step(L7, 0.9 * dt_max)
    with pytest.raises(IntegrationStepError) as err:
        check_step(L7, 1.1 * dt_max)
    assert "kvlcc2_l7" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(IntegrationStepError):
        simulate(np.zeros(6), 50.0, 100.0, L7, command=(0.0, 0.0))
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(IntegrationStepError):
            check_step(L7, bad)
    n0 = approach_n_rps(L7, 1.179)
    x0 = np.array([1.179, 0.001, 0.0, 0.0, 0.0, 0.0])
    for frac, expect_finite in ((0.95, True), (1.1, False)):
        x = x0.copy()
        with np.errstate(all="ignore"):
            for _ in range(40):
                try:
                    x = rk4_step(x, n0, 0.0, frac * dt_max, L7)
                except (ValueError, OverflowError):
                    x = np.full(6, np.nan)
                    break
        assert bool(np.all(np.isfinite(x)) and abs(x[1]) < 0.1) is expect_finite


def test_simulate_preallocates_and_stops() -> None:
    """simulate returns N+1 samples, honours stop(), and records actuator positions."""
    n0 = approach_n_rps(L7, 1.179)
    tr = simulate(np.array([1.179, 0, 0, 0, 0, 0.0]), 0.1, 10.0, L7,
                  command=(n0, math.radians(35)), n0_rps=n0)
    assert tr.states.shape == (101, 6) and tr.t_s[-1] == pytest.approx(10.0)
    # The rudder moves at 15.68 deg/s: 35 deg after about 2.2 s, never faster.
    rate = np.diff(tr.delta_rad) / 0.1
    assert np.max(rate) <= L7.rudder_rate_max_rad_s + 1e-12
    assert tr.delta_rad[-1] == pytest.approx(math.radians(35))
    stopped = simulate(np.array([1.179, 0, 0, 0, 0, 0.0]), 0.1, 100.0, L7,
                       command=(n0, 0.3), stop=lambda t, s: s[5] > 0.2)
    assert stopped.states[-1, 5] > 0.2 and stopped.t_s[-1] < 100.0
    derivs = derivatives(stopped.states[-1], n0, 0.3, L7)
    assert np.all(np.isfinite(derivs))


def test_rudder_limits() -> None:
    """The rudder saturates at ±rudder_max and moves at most rate × dt per step."""
    n, d = step_actuators(10.0, math.radians(80), 10.0, 0.0, 1.0, L7)
    assert d == pytest.approx(L7.rudder_rate_max_rad_s)
    for _ in range(10):
        n, d = step_actuators(10.0, math.radians(80), n, d, 1.0, L7)
    assert d == pytest.approx(L7.rudder_max_rad)
    _, d2 = step_actuators(10.0, -math.radians(80), n, d, 0.01, L7)
    assert d - d2 == pytest.approx(L7.rudder_rate_max_rad_s * 0.01)


def test_propeller_limits_and_lag() -> None:
    """n is clipped to [n_min, n_max], lags with the time constant and is rate limited."""
    state = ActuatorState(0.0, 0.0)
    tau = L7.prop_time_constant_s
    small_dt = 0.001
    state = state.step(1.0, 0.0, small_dt, L7)  # far from the rate limit: pure lag
    assert state.n_rps == pytest.approx(1.0 * (1.0 - math.exp(-small_dt / tau)))
    big = ActuatorState(0.0, 0.0).step(100.0, 0.0, 0.1, L7)
    assert big.n_rps == pytest.approx(L7.n_rate_max_rps_s * 0.1)  # rate limited
    n = 0.0
    for _ in range(200):
        n, _ = step_actuators(100.0, 0.0, n, 0.0, 0.1, L7)
    assert n == pytest.approx(L7.n_max_rps)
    n, _ = step_actuators(-5.0, 0.0, 0.05, 0.0, 10.0, L7)
    assert n == pytest.approx(L7.n_min_rps)
    arr_n, arr_d = step_actuators(np.array([100.0, -5.0]), np.array([1.0, -1.0]),
                                  np.zeros(2), np.zeros(2), 0.1, L7)
    assert arr_n.shape == (2,) and arr_d[0] == -arr_d[1]
