"""BOMPC's regime concern: the propeller's ahead/astern plans (docs/decisions.md D20).

The propeller's feasible set is [n_min, 0] ∪ [n_0, n_max] (no thrust between, D11), which no
single QP covers: the ship is in one regime, AHEAD or ASTERN, and a switch is weighed over a
longer look-ahead of propeller plans built here. Pure functions of the step's numbers.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mpc.bompc_qp import Limits

BRANCH_LOOKAHEAD = 3
"""The ahead/astern choice looks this many horizons ahead (D20)."""
REGIME_CHECK_EVERY = 3
"""...and is reconsidered every this many steps (it is a slow decision)."""
ASTERN_HOLDS_S = (5.0, 10.0, 20.0)
"""Brakings tried when going astern is considered: astern for this long, then ahead again."""
ASTERN_SEED_FRACTION = 0.25
"""In ASTERN, an n above this fraction of n_min is linearised from the box's astern edge."""
ASTERN_MOVE_SCALE = 0.1
"""In ASTERN, r1_move is scaled by this: the braking was decided by the look-ahead, and
astern thrust grows as n², so a QP that pays full move suppression only creeps (D20)."""


def lookahead_steps(n_p: int) -> int:
    """Steps of T_c the regime look-ahead covers."""
    return BRANCH_LOOKAHEAD * n_p


def ramp(lim: Limits, n_p: int) -> NDArray[np.float64]:
    """Δn of a full-rate ramp after 1, 2, ... steps of the look-ahead."""
    return np.arange(1, lookahead_steps(n_p) + 1) * lim.dn_max


def brakings(n_cmd: float, lim: Limits, trim: float, level: float, n_p: int, t_c_s: float
             ) -> list[NDArray[np.float64]]:
    """Braking plans (D20): from the last command to ``level`` astern at full rate, held
    there for each of ASTERN_HOLDS_S or for the whole look-ahead, then back up at full
    rate to the trim n. A ship that must shed speed in a turn brakes for seconds, not
    for the whole look-ahead, so each regime is judged by its best plan.
    """
    up = ramp(lim, n_p)
    steps = up.size
    down = np.maximum(level, n_cmd - up)
    plans = [down]
    for hold in ASTERN_HOLDS_S:
        k = max(1, round(hold / t_c_s))
        if k < steps:
            back = np.minimum(trim, down[k - 1] + up[: steps - k])
            plans.append(np.concatenate([down[:k], back]))
    return plans


def ramp_plan(n_cmd: float, lim: Limits, astern: bool, trim: float, n_p: int
              ) -> NDArray[np.float64]:
    """Full-rate propeller plan into a regime: down to n_min, or up to the trim n."""
    if astern:
        return np.maximum(lim.n_min, n_cmd - ramp(lim, n_p))
    return np.minimum(trim, n_cmd + ramp(lim, n_p))


def plan_full(plan: NDArray[np.float64], n_p: int) -> NDArray[np.float64]:
    """A propeller plan over the whole look-ahead (its last value held)."""
    k = lookahead_steps(n_p)
    return np.concatenate([plan, np.full(max(0, k - plan.size), plan[-1])])


def r1_move_in_force(r1_move: float, astern: bool) -> float:
    """r1_move in force: scaled down in ASTERN (ASTERN_MOVE_SCALE)."""
    return r1_move * (ASTERN_MOVE_SCALE if astern else 1.0)
