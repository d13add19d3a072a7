"""BOMPC's cost concern: Eq. 10 + Eq. 17 with the move and travel terms, and the terminal row.

Errors are normalised (docs/decisions.md D9): speed per service speed, heading in rad, moves
per actuator range. The QPs (mpc.bompc) are this cost linearised about the last command.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mpc.bompc_qp import Limits

if TYPE_CHECKING:
    from mpc.bompc import BompcParams


def terminal_scale(p: BompcParams) -> float:
    """Scale of the terminal speed row, so that Q1·row² = Q_T·error²."""
    return math.sqrt(p.q_terminal / p.q1) if p.q1 > 0.0 and p.q_terminal > 0.0 else 0.0


def true_cost(p: BompcParams, lim: Limits, e_u: NDArray[np.float64],
              e_psi: NDArray[np.float64], n_moves: NDArray[np.float64],
              d_moves: NDArray[np.float64], n_prev: float, d_prev: float, d_trim: float,
              r1_move: float) -> float:
    """Eq. 10 + Eq. 17 (+ the move and travel terms): the true cost of a rollout.

    Eq. 17's r2 weighs δ − d_trim (D25; d_trim = 0 is the paper's), r1_move is the one in
    force (scaled in ASTERN, D20).
    """
    dn = _moves(n_moves, n_prev) / lim.n_max
    dd = _moves(d_moves, d_prev) / lim.d_max
    nn = n_moves / lim.n_max
    dt = (d_moves - d_trim) / lim.d_max
    return (p.q1 * float(e_u @ e_u) + p.r1 * float(nn @ nn)
            + p.q2 * float(e_psi @ e_psi)
            + p.r2 * float(dt @ dt)
            + r1_move * float(dn @ dn) + p.r2_move * float(dd @ dd)
            + p.r1_travel * float(np.abs(dn).sum()) + p.r2_travel * float(np.abs(dd).sum()))

def _moves(z: NDArray[np.float64], prev: float) -> NDArray[np.float64]:
    """Δz_0 = z_0 − prev, Δz_i = z_i − z_{i−1} (np.diff with prepend, without its concatenate:
    this runs several times a step)."""
    dz = np.empty(z.size)
    dz[0] = z[0] - prev
    np.subtract(z[1:], z[:-1], out=dz[1:])
    return dz
