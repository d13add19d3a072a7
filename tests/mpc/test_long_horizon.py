"""BOMPC's long horizon (docs/decisions.md D34): the tail's steps integrate the model as a
fine rollout does, its blocked moves' sensitivities are the rollout's derivatives, the
target's forecast along it, and the QP's shape with the tail."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc.bompc import Bompc, BompcParams
from mpc.bompc_qp import bounds, limits
from mpc.environment import Environment
from mpc.guidance import Zone
from mpc.prediction import Horizon, Predictor
from mpc.target_filter import predict_target, predict_target_steps
from mpc.types import OwnShip, StepStatus, TargetTrack
from mpc.vessel import load_vessel

VESSEL = load_vessel("dtmb5415")
ZONE = Zone(500.0, 300.0, 20.0)
LONG = BompcParams(tail_steps=6, tail_moves=2)


def _own(u: float = 7.0, n: float = 1.3, delta: float = 0.0, psi: float = 0.0) -> OwnShip:
    return OwnShip(0.0, 0.0, 0.0, psi, u, 0.0, 0.0, n, delta)


def test_long_horizon_shape() -> None:
    """A head of N_P steps with N_C moves, then tail steps whose moves are blocked."""
    hz = Horizon.long(10, 1.0, 1, 2, 6, 15.0, 3, 2)
    assert hz.steps == 16 and hz.moves == 4
    assert hz.move_of_step.tolist() == [0] + [1] * 9 + [2, 2, 2, 3, 3, 3]
    assert hz.substeps.tolist() == [1] * 10 + [3] * 6
    assert hz.end_s[-1] == pytest.approx(10.0 + 90.0)
    assert hz.move_start_s.tolist() == [0.0, 1.0, 10.0, 55.0]
    with pytest.raises(ValueError, match="tail_moves"):
        Horizon.long(10, 1.0, 1, 1, 2, 15.0, 3, 3)


def test_bompc_tail_in_hull_times() -> None:
    """The tail's steps are tail_step_hull_times × L/U long at any scale, substepped to at
    most tail_substep_hull_times × L/U (and within RK4's stable step)."""
    for name in ("dtmb5415", "dtmb5415_2m"):
        v = load_vessel(name)
        ctrl = Bompc(v, ZONE, BompcParams(tail_steps=4, tail_moves=2, n_p=5))
        hz = ctrl._qp_horizon()
        unit = v.lpp_m / v.service_speed_mps
        assert hz.steps == 9 and hz.moves == 3
        np.testing.assert_allclose(hz.step_s[5:], unit)
        assert np.all(hz.step_s[5:] / hz.substeps[5:] <= 0.34 * unit + 1e-12)
        assert hz.substeps[5] == math.ceil(1.0 / 0.34)


def _errors(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Largest surge (m/s), heading (rad) and position (m) differences of two rollouts."""
    return np.array([np.max(np.abs(got[:, 0] - want[:, 0])),
                     np.max(np.abs(got[:, 2] - want[:, 2])),
                     np.max(np.hypot(got[:, 3] - want[:, 3], got[:, 4] - want[:, 4]))])


@pytest.mark.parametrize(("n_moves", "d_moves", "one_substep_fails"), [
    ([1.3, 1.5, 1.4], [0.02, -0.03, 0.0], True),
    ([1.6, 1.9, 1.2], [0.05, -0.05, 0.05], False),
])
def test_tail_rollout_is_as_accurate_as_the_head(n_moves: list[float], d_moves: list[float],
                                                 one_substep_fails: bool) -> None:
    """Against a rollout of the same moves in 0.05 s substeps, the long horizon (tail
    substeps of 5.1 s) is as far off as a rollout of 1 s substeps throughout, the head's
    discretisation (the actuators' zero-order hold, not RK4, dominates both), for the
    tail's gentle moves. One substep per 15 s tail step is visibly worse on the first case
    (0.9° of heading): the check can fail. (Hard rudder reversals in the tail cost more:
    docs/decisions.md D34.)"""
    ctrl = Bompc(VESSEL, ZONE, LONG)
    hz = ctrl._qp_horizon()
    assert np.all(hz.substeps[10:] == 3)

    def resampled(sub_s: float) -> Horizon:
        return Horizon(hz.step_s, np.maximum(1, np.round(hz.step_s / sub_s)).astype(np.int64),
                       hz.move_of_step)

    pred = Predictor(VESSEL, Environment(5.0, 0.0, 0.5, 1.0))
    s0 = np.array([7.0, 0.1, 0.002, 0.0, 0.0, 0.3])
    n, d = np.array(n_moves), np.array(d_moves)

    def roll(h: Horizon) -> np.ndarray:
        return pred.roll(s0, 1.3, 0.0, n, d, h, np.zeros(5))

    fine = roll(resampled(0.05))
    slack = np.array([1e-3, math.radians(0.01), 0.05])
    head_like = _errors(roll(resampled(1.0)), fine)
    assert np.all(_errors(roll(hz), fine) <= 1.1 * head_like + slack)
    one = Horizon(hz.step_s, np.ones(hz.steps, dtype=np.int64), hz.move_of_step)
    if one_substep_fails:
        assert np.any(_errors(roll(one), fine) > 1.1 * head_like + slack)


def test_blocked_moves_sensitivities_are_finite_differences() -> None:
    """Complex-step sensitivities to the head's and the tail's blocked moves agree with
    central differences of the long rollout; a tail move acts from its own start only."""
    hz = Horizon.long(10, 1.0, 1, 1, 6, 15.3, 3, 2)
    pred = Predictor(VESSEL, Environment())
    s0 = np.array([6.5, 0.0, 0.0, 0.0, 0.0, 0.1])
    n = np.array([1.5, 1.7, 1.2])
    d = np.array([0.02, -0.05, 0.03])
    bias = np.array([1e-3, 0.0, 0.0, 0.2, -0.1])
    _, sens = pred.roll_sens(s0, 1.4, 0.0, n, d, hz, bias)
    z = np.concatenate([n, d])
    for i in range(z.size):
        eps = 1e-6
        zp, zm = z.copy(), z.copy()
        zp[i] += eps
        zm[i] -= eps
        fd = (pred.roll(s0, 1.4, 0.0, zp[:3], zp[3:], hz, bias)
              - pred.roll(s0, 1.4, 0.0, zm[:3], zm[3:], hz, bias)) / (2.0 * eps)
        scale = max(1.0, float(np.max(np.abs(fd))))
        assert np.allclose(sens[i], fd, rtol=1e-5, atol=1e-5 * scale), i
    assert np.all(sens[1, :11] == 0.0) and np.all(sens[2, :14] == 0.0)
    assert np.max(np.abs(sens[2, 14:, 0])) > 0.0


def test_target_forecast_over_long_steps() -> None:
    """Equal steps give Eq. 4's numbers; long steps integrate it in parts of T_c; past the
    hold time the course and speed are held."""
    tr = TargetTrack(0.0, 100.0, -50.0, 0.3, 7.0, speed_rate_mps2=-0.02,
                     turn_rate_rad_s=0.01)
    a = predict_target(tr, 10, 1.0)
    b = predict_target_steps(tr, np.ones(10), 1.0)
    for f in ("x_m", "y_m", "course_rad", "speed_mps"):
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=0, atol=1e-9)
    fine = predict_target(tr, 40, 1.0)
    long = predict_target_steps(tr, np.array([10.0, 10.0, 20.0]), 1.0)
    np.testing.assert_allclose(long.x_m, fine.x_m[[0, 10, 20, 40]], atol=1e-9)
    held = predict_target_steps(tr, np.array([10.0, 10.0, 20.0]), 1.0, hold_after_s=15.0)
    assert held.course_rad.tolist() == pytest.approx([0.3, 0.4, 0.45, 0.45])
    assert held.speed_mps.tolist() == pytest.approx([7.0, 6.8, 6.7, 6.7])


def test_rate_rows_scale_with_the_time_between_moves() -> None:
    """A blocked move may change by the rate over the time since the last move's start."""
    lim = limits(VESSEL, BompcParams(), 7.0)
    b = bounds(1.3, 0.0, lim, 3, np.array([9.0, 45.0]))
    assert b.rate_h_n.tolist() == pytest.approx([9 * lim.dn_max, 45 * lim.dn_max] * 2)
    plain = bounds(1.3, 0.0, lim, 3)
    assert plain.rate_h_n.tolist() == pytest.approx([lim.dn_max] * 4)


def test_long_horizon_step_plans_the_tail() -> None:
    """With a tail, a step solves over N_C + tail_moves moves, keeps the plan for the next
    step's warm start, respects the limits, and speeds up far behind the target."""
    ctrl = Bompc(VESSEL, ZONE, LONG)
    own = _own(n=1.35)
    ctrl.reset(own)
    sp = ctrl.step(own, TargetTrack(0.0, 700.0, 0.0, 0.0, 7.0))
    assert sp.status is StepStatus.OK
    mem = ctrl._mem
    assert mem is not None and mem.plan_n is not None and mem.plan_n.size == 3
    assert sp.n_rps > 1.35
    lim = limits(VESSEL, ctrl.params, own.u_mps)
    assert abs(sp.n_rps - 1.35) <= lim.dn_max + 1e-9
    assert abs(sp.delta_rad) <= lim.dd_max + 1e-9
    near = Bompc(VESSEL, ZONE, LONG)
    near.reset(own)
    assert near.step(own, TargetTrack(0.0, 320.0, 0.0, 0.0, 7.0)).n_rps < 1.35


def test_tail_settings_are_checked() -> None:
    """More tail moves than tail steps, or an unknown tail objective, is an error."""
    with pytest.raises(ValueError, match="tail"):
        BompcParams(tail_steps=2, tail_moves=3)
    with pytest.raises(ValueError, match="tail_objective"):
        BompcParams(tail_steps=2, tail_objective="position")


def test_regime_look_ahead_reads_blocked_moves_in_time() -> None:
    """The regime look-ahead (D20) gets the QP's blocked moves as n per T_c: the head's
    move for N_P steps, then the tail's over the rest of its 3 × N_P steps; without a tail
    the moves are passed as they are."""
    ctrl = Bompc(VESSEL, ZONE, LONG)
    plan = ctrl._plan_of_moves(np.array([1.5, 1.2, 0.9]))
    assert plan.size == 30
    assert plan[:10].tolist() == [1.5] * 10 and plan[10:].tolist() == [1.2] * 20
    plain = Bompc(VESSEL, ZONE)
    assert plain._plan_of_moves(np.array([1.5])).tolist() == [1.5]
