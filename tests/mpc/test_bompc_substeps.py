"""BOMPC's rollout in a hard turn at low speed: finer RK4 substeps where one diverges.

The 2 m 5415 model is stable with one RK4 step per T_c = 1 s at service speed (the largest
stable step there is 1.54 s), but not on full rudder at 0.8 m/s with the propeller at
11 rev/s, where its fastest mode is some twenty times faster: the state own ship reached
on paper-sine after losing its bow antenna, where every step used to be held and the
Controller failsafe put the boat in HOLD.
"""

from __future__ import annotations

import math

import pytest

from mpc.bompc import Bompc, BompcParams
from mpc.guidance import Zone
from mpc.types import OwnShip, StepStatus, TargetTrack
from mpc.vessel import load_vessel

HARD_TURN = OwnShip(t_s=38.0, x_m=0.0, y_m=0.0, psi_rad=math.radians(340.0), u_mps=0.778,
                    v_mps=0.214, r_rad_s=0.158, n_rps=10.99, delta_rad=math.radians(35.0))
"""Own ship as the daemon saw it at t = 38 s of that run (paper-sine, bow antenna lost)."""
TARGET = TargetTrack(38.0, 4.1, -1.5, math.radians(-20.0), 1.0)


def _paper_sine_bompc() -> Bompc:
    # paper-sine's settings for the 2 m hull (MPC_NP 5, MPC_R1_MOVE 50, MPC_REG_TRAV 1)
    return Bompc(load_vessel("dtmb5415_2m"), Zone(7.0, 3.0, 0.5),
                 BompcParams(n_p=5, r1_move=50.0, regime_travel_weight=1.0))


def test_one_substep_diverges_in_the_hard_turn() -> None:
    ctrl = _paper_sine_bompc()
    ctrl.reset(HARD_TURN)
    assert ctrl._substeps == 1
    with pytest.raises(ArithmeticError, match="non-finite own-ship rollout"):
        ctrl._rollout(HARD_TURN, 11.0, math.radians(35.0), 5)


def test_a_step_in_the_hard_turn_is_solved_at_finer_substeps_and_not_held() -> None:
    ctrl = _paper_sine_bompc()
    ctrl.reset(HARD_TURN)
    sp = ctrl.step(HARD_TURN, TARGET)
    assert sp.status is StepStatus.OK, ctrl.last_error
    assert math.isfinite(sp.n_rps) and math.isfinite(sp.delta_rad)
    assert sp.detail["substeps"] > 1
    assert ctrl.failures == 0
    # ...and the next step on a calm state starts again from the service-speed count.
    calm = OwnShip(t_s=39.0, x_m=0.0, y_m=0.0, psi_rad=0.0, u_mps=1.0, v_mps=0.0,
                   r_rad_s=0.0, n_rps=sp.n_rps, delta_rad=sp.delta_rad)
    sp2 = ctrl.step(calm, TargetTrack(39.0, 5.0, 0.0, 0.0, 1.0))
    assert sp2.status is StepStatus.OK
    assert sp2.detail["substeps"] == 1.0
