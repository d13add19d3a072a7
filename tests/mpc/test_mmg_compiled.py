"""The compiled plant step gives the interpreted RK4's floats to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from mpc.environment import CALM, Environment
from mpc.integrate import rk4_step
from mpc.mmg import derivs_tuple, propeller_thrust_torque
from mpc.mmg_compiled import CompiledMmg
from mpc.vessel import load_vessel

ENVIRONMENTS = (
    CALM,
    Environment(7.0, 0.0, 1.5, np.pi),  # paper-square's wind and current
    Environment(1.0, 0.5, 0.0, 0.0),  # wind only
    Environment(0.0, 0.0, 0.8, 2.0),  # current only
)


@pytest.mark.parametrize("name", ["kvlcc2_l7", "dtmb5415", "dtmb5415_2m"])
@pytest.mark.parametrize("env", ENVIRONMENTS)
def test_compiled_step_equals_interpreted_step_bit_for_bit(name: str, env: Environment) -> None:
    """Ahead and astern, both rudder sides, drifting and turning: the same six floats."""
    vessel = load_vessel(name)
    mmg = CompiledMmg(vessel, env)
    rng = np.random.default_rng(7)
    speed = vessel.lpp_m ** 0.5
    for k in range(400):
        state = (float(rng.normal(0.4 * speed, 0.4 * speed)), float(rng.normal(0.0, 0.1 * speed)),
                 float(rng.normal(0.0, 0.02)), float(rng.normal(0.0, 50.0)),
                 float(rng.normal(0.0, 50.0)), float(rng.uniform(-7.0, 7.0)))
        n = float(rng.uniform(-0.5, 1.0) * vessel.n_max_rps) if k % 5 else 0.0
        delta = float(rng.uniform(-1.0, 1.0) * vessel.rudder_max_rad)
        dt = float(rng.choice([0.05, 0.1, 0.2]))
        want = tuple(rk4_step(np.array(state), n, delta, dt, vessel, env).tolist())
        assert mmg.rk4_step(state, n, delta, dt) == want, (state, n, delta, dt)
        u, v, r, _, _, psi = state
        assert mmg.derivs(u, v, r, psi, n, delta) == derivs_tuple(u, v, r, psi, n, delta,
                                                                 vessel, env)
        assert mmg.thrust_torque(u, v, r, n) == propeller_thrust_torque(u, v, r, n, vessel)


def test_compiled_step_keeps_a_diverged_state_non_finite() -> None:
    """A non-finite state stays non-finite (the plant refuses it), as interpreted."""
    vessel = load_vessel("dtmb5415")
    out = CompiledMmg(vessel, CALM).rk4_step((float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0), 1.0,
                                             0.0, 0.1)
    assert not all(np.isfinite(out))
