"""The compiled prediction (mpc.prediction) is the reference model, and its sensitivities
are the derivatives of that rollout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mpc.actuators import step_actuators
from mpc.environment import Environment
from mpc.integrate import rk4_step
from mpc.prediction import Horizon, Predictor
from mpc.vessel import load_vessel

VESSELS = Path(__file__).resolve().parents[2] / "mpc" / "vessels"
CASES = [
    ("dtmb5415", Environment(), 1.8, 0.2),
    ("dtmb5415", Environment(15.0, 1.5, 2.0, 1.6), -1.0, -0.3),
    ("kvlcc2_l7", Environment(3.0, 1.0, 0.2, 0.5), 8.0, 0.4),
    ("dtmb5415_2m", Environment(), 12.0, -0.2),
]


def _reference(vessel, env, s0, n0, d0, n_moves, d_moves, hz):
    """mpc.integrate.rk4_step and mpc.actuators.step_actuators, step by step."""
    st, na, da = s0.copy(), n0, d0
    out = [st[[0, 1, 5, 3, 4, 2]].copy()]
    for j in range(hz.steps):
        k = hz.move_of_step[j]
        h = hz.step_s[j] / hz.substeps[j]
        for _ in range(hz.substeps[j]):
            na, da = step_actuators(n_moves[k], d_moves[k], na, da, h, vessel)
            st = rk4_step(st, na, da, h, vessel, env)
        out.append(st[[0, 1, 5, 3, 4, 2]].copy())
    return np.array(out)


@pytest.mark.parametrize(("name", "env", "n_cmd", "d_cmd"), CASES)
def test_rollout_is_the_reference_model(name: str, env: Environment, n_cmd: float,
                                        d_cmd: float) -> None:
    """Same states as mpc.mmg + mpc.integrate + mpc.actuators, to round-off."""
    v = load_vessel(VESSELS / f"{name}.toml")
    u0 = 0.6 * v.service_speed_mps
    s0 = np.array([u0, 0.05 * u0, 0.3 * u0 / v.lpp_m * 0.01, 10.0, -3.0, 0.4])
    hz = Horizon(np.array([1.0, 1.0, 2.0, 2.0, 4.0]), np.array([2, 2, 3, 3, 5]),
                 np.array([0, 1, 1, 2, 2]))
    n_moves = np.clip(np.array([n_cmd, 0.8 * n_cmd, n_cmd]), v.n_min_rps, v.n_max_rps)
    d_moves = np.array([d_cmd, -d_cmd, 0.5 * d_cmd])
    pred = Predictor(v, env)
    got = pred.roll(s0, 0.5 * n_cmd, 0.0, n_moves, d_moves, hz, np.zeros(5))
    want = _reference(v, env, s0, 0.5 * n_cmd, 0.0, n_moves, d_moves, hz)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(("name", "env", "n_cmd", "d_cmd"), CASES)
def test_sensitivities_are_the_rollouts_derivatives(name: str, env: Environment,
                                                    n_cmd: float, d_cmd: float) -> None:
    """Complex-step sensitivities agree with central differences of the rollout."""
    v = load_vessel(VESSELS / f"{name}.toml")
    u0 = 0.6 * v.service_speed_mps
    s0 = np.array([u0, 0.0, 0.0, 0.0, 0.0, 0.2])
    hz = Horizon.uniform(8, 1.0, 2, moves=2)
    n_moves = np.clip(np.array([n_cmd, 0.9 * n_cmd]), v.n_min_rps, v.n_max_rps)
    d_moves = np.array([0.3 * d_cmd, 0.2 * d_cmd])  # inside the rudder rate: δ moves count
    pred = Predictor(v, env)
    bias = np.array([1e-3, -2e-3, 1e-5, 0.1 * u0, -0.05 * u0])  # accelerations, a current
    out, sens = pred.roll_sens(s0, n_moves[0], 0.0, n_moves, d_moves, hz, bias)
    assert np.array_equal(out, pred.roll(s0, n_moves[0], 0.0, n_moves, d_moves, hz, bias))
    z = np.concatenate([n_moves, d_moves])
    for i in range(z.size):
        eps = 1e-6 * max(1.0, abs(z[i]))
        zp, zm = z.copy(), z.copy()
        zp[i] += eps
        zm[i] -= eps
        fd = (pred.roll(s0, n_moves[0], 0.0, zp[:2], zp[2:], hz, bias)
              - pred.roll(s0, n_moves[0], 0.0, zm[:2], zm[2:], hz, bias)) / (2.0 * eps)
        scale = max(1.0, float(np.max(np.abs(fd))))
        assert np.allclose(sens[i], fd, rtol=1e-5, atol=1e-5 * scale), i
    # A later move cannot act before its step; the first rudder move turns the ship.
    assert np.all(sens[1, :2] == 0.0) and np.all(sens[3, :2] == 0.0)
    assert np.max(np.abs(sens[2, :, 2])) > 0.0
