"""BOMPC's QP concern: limits in force, boxes, move terms, and the solve.

Box and rate limits together are a box (docs/decisions.md D8); the L1 travel term (D22) is
made linear by splitting each move into up and down parts; the QP itself goes to the
qpsolvers backend chosen by measurement (D16, D24).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mpc.steady import zero_thrust_rps
from mpc.vessel import Vessel

if TYPE_CHECKING:
    from mpc.bompc import BompcParams

QpSolve = Callable[[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                    NDArray[np.float64], NDArray[np.float64] | None,
                    NDArray[np.float64] | None], NDArray[np.float64]]
"""(P, c, lb, ub, G, h) → z: one QP solve."""


@dataclass(frozen=True, slots=True)
class Limits:
    """Box and rate limits in force for one step (vessel file ∩ configured caps)."""

    n_min: float
    n_max: float
    dn_max: float
    """Largest change of n per step (Δn_max · T_c)."""
    d_max: float
    dd_max: float
    """Largest change of δ per step (Δδ_max · T_c)."""

    n_floor: float = 0.0
    """Zero-thrust rev/s at the current speed (0 when the floor is off)."""

    def n_box(self, n_prev: float) -> tuple[float, float]:
        """Box and rate limits together are a box (docs/decisions.md D8).

        Below the zero-thrust floor the propeller gives no thrust and the rollout's
        sensitivity to n vanishes (the trap in docs/decisions.md D11); the box's lower
        edge is raised to the floor, or as far towards it as the rate limit allows.
        """
        hi = min(self.n_max, n_prev + self.dn_max)
        lo = max(self.n_min, n_prev - self.dn_max, min(self.n_floor, hi))
        return (lo, hi) if lo <= hi else (hi, hi)

    def n_rate_box(self, n_prev: float) -> tuple[float, float]:
        """The propeller's hard limits for the next command: box and rate, no floor."""
        lo = max(self.n_min, n_prev - self.dn_max)
        hi = min(self.n_max, n_prev + self.dn_max)
        return (lo, hi) if lo <= hi else (hi, hi)

    def d_box(self, d_prev: float) -> tuple[float, float]:
        """The rudder's box for the next command."""
        lo = max(-self.d_max, d_prev - self.dd_max)
        hi = min(self.d_max, d_prev + self.dd_max)
        return (lo, hi) if lo <= hi else (0.0, 0.0)


def limits(vessel: Vessel, p: BompcParams, u_mps: float) -> Limits:
    """The limits in force this step: the vessel file's, capped by the parameters."""
    n_max = min(vessel.n_max_rps, p.n_max_rps)
    floor = min(zero_thrust_rps(vessel, u_mps), n_max) if p.zero_thrust_floor else 0.0
    return Limits(
        n_min=vessel.n_min_rps,
        n_max=n_max,
        dn_max=min(vessel.n_rate_max_rps_s, p.n_rate_max_rps_s) * p.t_c_s,
        d_max=min(vessel.rudder_max_rad, p.rudder_max_rad),
        dd_max=min(vessel.rudder_rate_max_rad_s, p.rudder_rate_max_rad_s) * p.t_c_s,
        n_floor=floor,
    )


@dataclass(frozen=True, slots=True)
class Bounds:
    """The QP's boxes per actuator and, with N_C > 1, the rate rows between moves."""

    lb_n: NDArray[np.float64]
    ub_n: NDArray[np.float64]
    lb_d: NDArray[np.float64]
    ub_d: NDArray[np.float64]
    rate_g: NDArray[np.float64] | None
    rate_h_n: NDArray[np.float64]
    rate_h_d: NDArray[np.float64]


def bounds(n_prev: float, d_prev: float, lim: Limits, nc: int,
           gaps: NDArray[np.float64] | None = None) -> Bounds:
    """Box for the first move; with N_C > 1, the rate limits between moves as G z ≤ h.

    ``gaps`` (nc − 1) are the times between consecutive moves' starts in T_c (None: all 1),
    for a horizon whose later moves are blocked over several steps (D34).
    """
    n_lo, n_hi = lim.n_box(n_prev)
    d_lo, d_hi = lim.d_box(d_prev)
    lb_n = np.full(nc, lim.n_min)
    ub_n = np.full(nc, lim.n_max)
    lb_d = np.full(nc, -lim.d_max)
    ub_d = np.full(nc, lim.d_max)
    lb_n[0], ub_n[0], lb_d[0], ub_d[0] = n_lo, n_hi, d_lo, d_hi
    rate_g = None
    if nc > 1:
        diff = np.zeros((nc - 1, nc))
        diff[np.arange(nc - 1), np.arange(1, nc)] = 1.0
        diff[np.arange(nc - 1), np.arange(nc - 1)] = -1.0
        rate_g = np.vstack([diff, -diff])
    if gaps is None:  # every move one T_c after the last (np.tile costs ~10 µs a call)
        return Bounds(lb_n, ub_n, lb_d, ub_d, rate_g,
                      np.full(2 * (nc - 1), lim.dn_max), np.full(2 * (nc - 1), lim.dd_max))
    g_t = np.asarray(gaps, dtype=float)
    return Bounds(lb_n, ub_n, lb_d, ub_d, rate_g,
                  np.tile(lim.dn_max * g_t, 2), np.tile(lim.dd_max * g_t, 2))


def move_terms(nc: int, prev: float, weight: float, scale: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """P and c of weight·|Δz/scale|², Δz_0 = z_0 − prev, Δz_i = z_i − z_{i−1}."""
    dtd, d_t_e1 = _move_structure(nc)
    w = weight / scale**2
    return 2.0 * w * dtd, -2.0 * w * (d_t_e1 * prev)


_MOVE_STRUCTURES: dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}


def _move_structure(nc: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """DᵀD and Dᵀe₁ of the move operator D (Δz = D z − e₁·prev), built once per N_C."""
    got = _MOVE_STRUCTURES.get(nc)
    if got is None:
        d = np.eye(nc) - np.eye(nc, k=-1)
        e1 = np.zeros(nc)
        e1[0] = 1.0
        got = (d.T @ d, d.T @ e1)
        for a in got:
            a.setflags(write=False)
        _MOVE_STRUCTURES[nc] = got
    return got


def solve_travel(big_p: NDArray[np.float64], big_c: NDArray[np.float64],
                 lb: NDArray[np.float64], ub: NDArray[np.float64],
                 g: NDArray[np.float64] | None, h: NDArray[np.float64] | None,
                 blocks: list[tuple[float, float | NDArray[np.float64], float]],
                 solve: QpSolve
                 ) -> NDArray[np.float64]:
    """min ½zᵀPz + cᵀz + Σ_blocks λ Σ|Δz_i| over the box and rates, as a QP (D22).

    z is one block of N_C moves per actuator, each block with (prev, rate, λ); rate is
    one largest change for every move, or one per move (blocked moves, D34). The
    travel term is split into up and down moves, Δz = a − b with a, b ≥ 0, so that
    z = prev + T(a − b) (T: lower-triangular ones) and λ Σ(a + b) is linear. A first
    move's box is a box on (a_0, b_0); later moves' rates are boxes on (a_i, b_i) and
    their ±limits rows G w ≤ h. At the optimum a_i b_i = 0. With every λ = 0 this is
    the plain QP (the rate rows g, h are then used as given). ``solve`` is the QP solve.
    """
    if all(lam <= 0.0 for _, _, lam in blocks):
        return solve(big_p, big_c, lb, ub, g, h)
    nb = len(blocks)
    nc = lb.size // nb
    m, m_t, later = _travel_structure(nb, nc)
    prev_z = np.empty(nb * nc)
    w_lb = np.zeros(2 * nb * nc)
    w_ub = np.empty(2 * nb * nc)
    lam_w = np.empty(2 * nb * nc)
    for i, (prev, rate, lam) in enumerate(blocks):
        rw = 2 * i * nc
        prev_z[i * nc:(i + 1) * nc] = prev
        w_ub[rw:rw + nc] = rate
        w_ub[rw + nc:rw + 2 * nc] = rate
        lam_w[rw:rw + 2 * nc] = max(lam, 0.0)
        lo, hi = lb[i * nc], ub[i * nc]
        w_lb[rw], w_ub[rw] = max(0.0, lo - prev), max(0.0, hi - prev)
        w_lb[rw + nc], w_ub[rw + nc] = max(0.0, prev - hi), max(0.0, prev - lo)
    p_w = m_t @ big_p @ m
    p_w += (1e-9 * float(np.max(np.diag(p_w))) + 1e-12) * np.eye(p_w.shape[0])
    c_w = m_t @ (big_p @ prev_z + big_c) + lam_w
    g_w = h_w = None
    if later is not None:
        g_w = np.vstack([m[later], -m[later]])
        h_w = np.concatenate([ub[later] - prev_z[later], prev_z[later] - lb[later]])
    w = solve(p_w, c_w, w_lb, w_ub, g_w, h_w)
    return prev_z + m @ w


_TRAVEL_STRUCTURES: dict[tuple[int, int], tuple[NDArray[np.float64], NDArray[np.float64],
                                                 NDArray[np.intp] | None]] = {}


def _travel_structure(nb: int, nc: int
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp] | None]:
    """z = prev + M w for nb blocks of nc moves (w: up and down moves), Mᵀ, and the rows of
    the later moves (None with nc = 1); built once per shape, as each step asks again."""
    key = (nb, nc)
    got = _TRAVEL_STRUCTURES.get(key)
    if got is None:
        tri = np.tril(np.ones((nc, nc)))
        m = np.zeros((nb * nc, 2 * nb * nc))
        for i in range(nb):
            rz, rw = slice(i * nc, (i + 1) * nc), 2 * i * nc
            m[rz, rw:rw + nc], m[rz, rw + nc:rw + 2 * nc] = tri, -tri
        later = (np.array([i * nc + j for i in range(nb) for j in range(1, nc)])
                 if nc > 1 else None)
        m.setflags(write=False)
        got = (m, np.ascontiguousarray(m.T), later)
        _TRAVEL_STRUCTURES[key] = got
    return got


# Backends that take sparse matrices natively: give them G z ≤ h in CSC form, built here,
# rather than lb/ub, which qpsolvers would convert to sparse rows on every call (measured:
# clarabel 0.88 ms with lb/ub against 0.16 ms with CSC G). Dense backends take lb/ub as is.
_SPARSE_BACKENDS = frozenset({"clarabel", "osqp", "scs", "ecos", "cvxopt", "highs", "qpalm",
                              "gurobi", "mosek", "piqp_sparse"})


def solve_box_qp(big_p: NDArray[np.float64], big_c: NDArray[np.float64],
                 lb: NDArray[np.float64], ub: NDArray[np.float64],
                 g: NDArray[np.float64] | None, h: NDArray[np.float64] | None,
                 solver: str) -> NDArray[np.float64]:
    """Solve a small box-constrained QP with the named qpsolvers backend; raise if it fails."""
    import qpsolvers
    import scipy.sparse as sp

    if g is None or h is None or h.size == 0:
        g = h = None
    try:
        if solver in _SPARSE_BACKENDS:
            k = lb.size
            rows = [np.eye(k), -np.eye(k)] + ([g] if g is not None else [])
            rhs = [ub, -lb] + ([h] if h is not None else [])
            sol = qpsolvers.solve_qp(sp.csc_matrix(big_p), big_c,
                                     G=sp.csc_matrix(np.vstack(rows)),
                                     h=np.concatenate(rhs), solver=solver)
        else:
            sol = qpsolvers.solve_qp(big_p, big_c, G=g, h=h, lb=lb, ub=ub, solver=solver)
    except (qpsolvers.QPError, ValueError) as exc:
        raise ArithmeticError(f"QP solver {solver} failed: {exc}") from exc
    if sol is None or not np.all(np.isfinite(sol)):
        raise ArithmeticError(f"QP solver {solver} found no solution")
    return np.asarray(sol, dtype=float)
