"""The controller's prediction: MMG rollouts and their exact sensitivities, compiled.

BOMPC predicts its own ship many times per step (the nominal rollout, the sensitivities of
the predicted surge speed and heading to every decision variable, trial rollouts, the
ahead/astern look-ahead). This module is the same model as ``mpc.mmg`` (Yasukawa & Yoshimura
2015, Eq. 4-26, astern and wind as there), the same RK4 as ``mpc.integrate`` and the same
actuator limits as ``mpc.actuators``, written once more as numba-compiled loops so that one
rollout costs microseconds instead of a third of a millisecond of interpreted Python.
``tests/test_mpc_prediction.py`` holds it to the reference model to 1e-9.

Sensitivities are exact: complex-step differentiation (Squire & Trapp 1998, SIAM Rev. 40;
Martins, Sturdza & Alonso 2003, ACM TOMS 29): perturb one decision variable by i·h with
h = 1e-30 and ∂y/∂z = Im y / h, to machine precision, with no subtractive cancellation and
no step size to tune. Branches (the zero-thrust clamp, rate limits, the γ_R switch) follow the
real part, so the derivative is the one of the branch the rollout is on, like an analytic
Jacobian's. The same compiled code runs on float64 (values) and complex128 (derivatives).

A rollout is a sequence of prediction steps of given lengths (s) with the moves held over
given steps (``move_of_step``): N_P steps of T_c with N_C moves, or a long horizon of coarse
steps with blocked moves. ``bias`` holds accelerations (surge, sway m/s², yaw rad/s²) added
each substep and an estimated current (north, east m/s) added to the environment's: the
disturbances the observers see and the model does not (docs/decisions.md D12, D25).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, types
from numba.extending import overload
from numpy.typing import NDArray

from mpc.environment import Environment, wind_table
from mpc.mmg import PACKED_HULL_PROPELLER_RUDDER, packed_model_constants
from mpc.vessel import Vessel

__all__ = ["Horizon", "Predictor"]

_CS_H = 1e-30
"""Complex step (the derivative is Im(y)/h exactly; h only has to keep h² below round-off)."""

# Indices into the packed constant vector (one float64 array: numba takes no Python objects).
(_L, _M11, _M22, _M23, _M33, _DET, _MXG, _HXL, _HNL,
 _R0, _XVV, _XVR, _XRR, _XVVVV,
 _YV, _YR, _YVVV, _YVVR, _YVRR, _YRRR,
 _NV, _NR, _NVVV, _NVVR, _NVRR, _NRRR,
 _DP, _NPROP, _OMTP, _WP0, _XP, _K0, _K1, _K2, _AST, _JMAX, _RD4, _SLIPK,
 _ETA, _EPS, _KAPPA, _LR, _GM, _GP, _FNK, _OMTR, _OPAH, _XRAH, _UFL,
 _CN, _CE, _WN, _WE,
 _DMAX, _DRATE, _NRATE, _TAU, _NMIN, _NMAXV, _NCONST) = range(60)
assert _UFL + 1 == PACKED_HULL_PROPELLER_RUDDER  # the shared part of the vector


def _atan2(y, x):
    """atan2 for floats, and its complex-step extension (placeholder for numba's overload)."""
    raise NotImplementedError


@overload(_atan2)
def _atan2_impl(y, x):
    if isinstance(y, types.Float) and isinstance(x, types.Float):
        return lambda y, x: math.atan2(y, x)

    def impl(y, x):
        yr, xr = y.real, x.real
        return math.atan2(yr, xr) + 1j * ((xr * y.imag - yr * x.imag) / (xr * xr + yr * yr))
    return impl


@njit(cache=True, inline="always")
def _max0(x):
    return x if x.real > 0.0 else x * 0.0


@njit(cache=True, inline="always")
def _clip(x, lo, hi):
    if x.real < lo:
        return x * 0.0 + lo
    if x.real > hi:
        return x * 0.0 + hi
    return x


@njit(cache=True, inline="always")
def _curve(c, u_in, n_abs):
    """ρD⁴(k0 n² + k1 n J' + k2 J'²), J' = u_in/D clamped to [0, J_max n] (mmg._curve)."""
    jn = u_in / c[_DP]
    if jn.real < 0.0:
        jn = jn * 0.0
    lim = c[_JMAX] * n_abs
    if jn.real > lim.real:
        jn = lim
    return c[_RD4] * (c[_K0] * n_abs * n_abs + c[_K1] * n_abs * jn + c[_K2] * jn * jn)


@njit(cache=True)
def _rhs(c, kx, ky, kn, u, v, r, psi, n, delta, cn, ce):
    """(u̇, v̇, ṙ) of mmg._derivs, scalar, for float or complex arguments; (cn, ce) is the
    current (m/s north, east)."""
    cos_psi = np.cos(psi)
    sin_psi = np.sin(psi)
    if cn != 0.0 or ce != 0.0:
        u_c = cn * cos_psi + ce * sin_psi
        v_c = -cn * sin_psi + ce * cos_psi
    else:
        u_c = cos_psi * 0.0
        v_c = cos_psi * 0.0
    u_r = u - u_c
    v_r = v - v_c
    L = c[_L]
    uu = u_r * u_r + v_r * v_r
    U = np.sqrt(uu) if uu.real > 1e-24 else uu * 0.0
    U_eff = U if U.real > c[_UFL] else U * 0.0 + c[_UFL]
    v_nd = v_r / U_eff
    r_nd = r * L / U_eff
    U2 = U_eff * U_eff
    v2 = v_nd * v_nd
    r2 = r_nd * r_nd
    ua = u_r if u_r.real >= 0.0 else -u_r
    x_h = c[_HXL] * (-c[_R0] * u_r * ua + U2 * (c[_XVV] * v2 + c[_XVR] * v_nd * r_nd
                                                + c[_XRR] * r2 + c[_XVVVV] * v2 * v2))
    y_h = c[_HXL] * U2 * (c[_YV] * v_nd + c[_YR] * r_nd + c[_YVVV] * v2 * v_nd
                          + c[_YVVR] * v2 * r_nd + c[_YVRR] * v_nd * r2 + c[_YRRR] * r2 * r_nd)
    n_h = c[_HNL] * U2 * (c[_NV] * v_nd + c[_NR] * r_nd + c[_NVVV] * v2 * v_nd
                          + c[_NVVR] * v2 * r_nd + c[_NVRR] * v_nd * r2 + c[_NRRR] * r2 * r_nd)
    beta = np.arcsin(-v_nd)
    beta_p = beta - c[_XP] * r_nd
    w_p = c[_WP0] * np.exp(-4.0 * beta_p * beta_p)
    u_p = (1.0 - w_p) * u_r
    ahead = n.real >= 0.0  # Eq. 10-12 ahead; astern: the mirrored curve (mmg._thrust)
    thrust = _max0(_curve(c, u_p, n)) if ahead else -c[_AST] * _max0(_curve(c, -u_p, -n))
    x_p = c[_OMTP] * c[_NPROP] * thrust
    u_p_pos = _max0(u_p)
    t_race = _max0(thrust)
    q = u_p_pos * u_p_pos + c[_SLIPK] * t_race
    sq = np.sqrt(q) if q.real > 1e-24 else q * 0.0
    slip = u_p_pos + c[_KAPPA] * (sq - u_p_pos)
    if u_p.real >= 0.0:
        q2 = c[_ETA] * slip * slip + (1.0 - c[_ETA]) * u_p_pos * u_p_pos
        u_rud = c[_EPS] * (np.sqrt(q2) if q2.real > 1e-24 else q2 * 0.0)
    else:
        u_rud = c[_EPS] * u_p
    beta_r = beta - c[_LR] * r_nd
    gamma_r = c[_GM] if beta_r.real < 0.0 else c[_GP]
    v_rud = U * gamma_r * beta_r
    alpha_r = delta - _atan2(v_rud, u_rud)
    f_n = c[_FNK] * (u_rud * u_rud + v_rud * v_rud) * np.sin(alpha_r)
    sin_d = np.sin(delta)
    cos_d = np.cos(delta)
    x_f = x_h + x_p - c[_OMTR] * f_n * sin_d
    y_f = y_h - c[_OPAH] * f_n * cos_d
    n_f = n_h - c[_XRAH] * f_n * cos_d
    # Wind (Isherwood 1972, mpc.environment.wind_loads) on the ground velocity; without
    # wind the air is at rest and the ship's own motion still makes air drag.
    uw = c[_WN] * cos_psi + c[_WE] * sin_psi
    vw = -c[_WN] * sin_psi + c[_WE] * cos_psi
    u_rel = u - uw
    v_rel = v - vw
    speed2 = u_rel * u_rel + v_rel * v_rel
    gamma = _atan2(v_rel, u_rel)
    side = -1.0 if gamma.real < 0.0 else 1.0
    g = gamma * side
    step = math.pi / 18.0
    pos = g / step
    nn = kx.size
    i = int(pos.real) if pos.real < nn else nn - 2
    if i > nn - 2:
        i = nn - 2
    f = pos - i
    x_f = x_f + speed2 * (kx[i] + f * (kx[i + 1] - kx[i]))
    y_f = y_f - side * speed2 * (ky[i] + f * (ky[i + 1] - ky[i]))
    n_f = n_f - side * speed2 * (kn[i] + f * (kn[i + 1] - kn[i]))
    du_r = (x_f + c[_M22] * v_r * r + c[_MXG] * r * r) / c[_M11]
    b_y = y_f - c[_M11] * u_r * r
    b_n = n_f - c[_MXG] * u_r * r
    dv_r = (c[_M33] * b_y - c[_M23] * b_n) * c[_DET]
    dr = (c[_M22] * b_n - c[_M23] * b_y) * c[_DET]
    return du_r + r * v_c, dv_r - r * u_c, dr


@njit(cache=True)
def _roll(c, kx, ky, kn, s0, n0, d0, n_moves, d_moves, move_of_step, step_s, subs, bias,
          out):
    """RK4 rollout (integrate._rk4_scalar) with the actuators (actuators.step_actuators).

    out[j] = (u, v, psi, x, y, r) after j steps; out[0] is the start. Moves may be complex.
    """
    u = s0[0] + 0.0 * n_moves[0]
    v = s0[1] + 0.0 * n_moves[0]
    r = s0[2] + 0.0 * n_moves[0]
    x = s0[3] + 0.0 * n_moves[0]
    y = s0[4] + 0.0 * n_moves[0]
    psi = s0[5] + 0.0 * n_moves[0]
    n_act = n0 + 0.0 * n_moves[0]
    d_act = d0 + 0.0 * n_moves[0]
    out[0, 0], out[0, 1], out[0, 2], out[0, 3], out[0, 4], out[0, 5] = u, v, psi, x, y, r
    cn = c[_CN] + bias[3]
    ce = c[_CE] + bias[4]
    for j in range(step_s.size):
        k = move_of_step[j]
        m = subs[j]
        h = step_s[j] / m
        nc = _clip(n_moves[k], c[_NMIN], c[_NMAXV])
        dc = _clip(d_moves[k], -c[_DMAX], c[_DMAX])
        d_step = c[_DRATE] * h
        n_step = c[_NRATE] * h
        gain = 1.0 - math.exp(-h / c[_TAU]) if c[_TAU] > 0.0 else 1.0
        for _ in range(m):
            d_act = d_act + _clip(dc - d_act, -d_step, d_step)
            n_act = n_act + _clip(gain * (nc - n_act), -n_step, n_step)
            hh = 0.5 * h
            a1, b1, c1 = _rhs(c, kx, ky, kn, u, v, r, psi, n_act, d_act, cn, ce)
            cp, sp = np.cos(psi), np.sin(psi)
            x1, y1, p1 = u * cp - v * sp, u * sp + v * cp, r
            u2, v2, r2, ps2 = u + hh * a1, v + hh * b1, r + hh * c1, psi + hh * p1
            a2, b2, c2 = _rhs(c, kx, ky, kn, u2, v2, r2, ps2, n_act, d_act, cn, ce)
            cp, sp = np.cos(ps2), np.sin(ps2)
            x2, y2, p2 = u2 * cp - v2 * sp, u2 * sp + v2 * cp, r2
            u3, v3, r3, ps3 = u + hh * a2, v + hh * b2, r + hh * c2, psi + hh * p2
            a3, b3, c3 = _rhs(c, kx, ky, kn, u3, v3, r3, ps3, n_act, d_act, cn, ce)
            cp, sp = np.cos(ps3), np.sin(ps3)
            x3, y3, p3 = u3 * cp - v3 * sp, u3 * sp + v3 * cp, r3
            u4, v4, r4, ps4 = u + h * a3, v + h * b3, r + h * c3, psi + h * p3
            a4, b4, c4 = _rhs(c, kx, ky, kn, u4, v4, r4, ps4, n_act, d_act, cn, ce)
            cp, sp = np.cos(ps4), np.sin(ps4)
            x4, y4, p4 = u4 * cp - v4 * sp, u4 * sp + v4 * cp, r4
            s6 = h / 6.0
            u = u + s6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4) + bias[0] * h
            v = v + s6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) + bias[1] * h
            r = r + s6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4) + bias[2] * h
            x = x + s6 * (x1 + 2.0 * x2 + 2.0 * x3 + x4)
            y = y + s6 * (y1 + 2.0 * y2 + 2.0 * y3 + y4)
            psi = psi + s6 * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
        out[j + 1, 0], out[j + 1, 1], out[j + 1, 2] = u, v, psi
        out[j + 1, 3], out[j + 1, 4], out[j + 1, 5] = x, y, r


@njit(cache=True)
def _roll_sens(c, kx, ky, kn, s0, n0, d0, n_moves, d_moves, move_of_step, step_s, subs,
               bias, first, out, sens):
    """Values (out, as _roll) and sens[i] = ∂out/∂z_i for z = (n moves, δ moves), from
    z_first on (rows before it are left as they are)."""
    _roll(c, kx, ky, kn, s0, n0, d0, n_moves, d_moves, move_of_step, step_s, subs, bias, out)
    nn = n_moves.size
    cbuf = np.empty(out.shape, dtype=np.complex128)
    for i in range(first, nn + d_moves.size):
        zn = n_moves.astype(np.complex128)
        zd = d_moves.astype(np.complex128)
        if i < nn:
            zn[i] += 1j * _CS_H
        else:
            zd[i - nn] += 1j * _CS_H
        _roll(c, kx, ky, kn, s0, n0, d0, zn, zd, move_of_step, step_s, subs, bias, cbuf)
        for a in range(out.shape[0]):
            for b in range(out.shape[1]):
                sens[i, a, b] = cbuf[a, b].imag / _CS_H


def _pack(vessel: Vessel, env: Environment) -> NDArray[np.float64]:
    p = np.zeros(_NCONST)
    p[:_UFL + 1] = packed_model_constants(vessel)
    cn, ce = env.current_ne_mps()
    wn, we = env.wind_ne_mps()
    p[[_CN, _CE, _WN, _WE]] = cn, ce, wn, we
    p[[_DMAX, _DRATE, _NRATE, _TAU, _NMIN, _NMAXV]] = (
        vessel.rudder_max_rad, vessel.rudder_rate_max_rad_s, vessel.n_rate_max_rps_s,
        vessel.prop_time_constant_s, vessel.n_min_rps, vessel.n_max_rps)
    return p


@dataclass(frozen=True, slots=True)
class Horizon:
    """The prediction steps: their lengths (s), RK4 substeps, and the move each one holds."""

    step_s: NDArray[np.float64]
    substeps: NDArray[np.int64]
    move_of_step: NDArray[np.int64]

    @property
    def steps(self) -> int:
        """Number of prediction steps."""
        return int(self.step_s.size)

    @property
    def moves(self) -> int:
        """Number of moves (each held over its steps)."""
        return int(self.move_of_step.max()) + 1

    @classmethod
    def uniform(cls, steps: int, step_s: float, substeps: int, moves: int = 1) -> Horizon:
        """``steps`` equal steps; with ``moves`` > 1 move i holds from step i on (N_C)."""
        mos = np.minimum(np.arange(steps), moves - 1)
        return cls(np.full(steps, float(step_s)), np.full(steps, int(substeps), dtype=np.int64),
                   mos.astype(np.int64))

    @classmethod
    def long(cls, steps: int, step_s: float, substeps: int, moves: int, tail_steps: int,
             tail_step_s: float, tail_substeps: int, tail_moves: int) -> Horizon:
        """A head of ``steps`` equal steps with ``moves`` moves (as ``uniform``), then a tail
        of ``tail_steps`` steps of ``tail_step_s`` (each of ``tail_substeps`` RK4 substeps)
        whose moves are blocked: ``tail_moves`` moves, each held over consecutive tail steps
        (the first ones get the extra step when the division is not even)."""
        if tail_steps < 1 or not 1 <= tail_moves <= tail_steps:
            raise ValueError(f"a tail needs 1 ≤ tail_moves ≤ tail_steps, got {tail_moves} "
                             f"moves over {tail_steps} steps")
        head = cls.uniform(steps, step_s, substeps, moves)
        tail_mos = moves + (np.arange(tail_steps) * tail_moves) // tail_steps
        return cls(np.concatenate([head.step_s, np.full(tail_steps, float(tail_step_s))]),
                   np.concatenate([head.substeps,
                                   np.full(tail_steps, int(tail_substeps), dtype=np.int64)]),
                   np.concatenate([head.move_of_step, tail_mos]).astype(np.int64))

    @property
    def end_s(self) -> NDArray[np.float64]:
        """Time (s) at the end of each step, from the start of the horizon."""
        return np.cumsum(self.step_s)

    @property
    def move_start_s(self) -> NDArray[np.float64]:
        """Time (s) at which each move takes over (move 0 at 0)."""
        starts = np.concatenate([[0.0], self.end_s[:-1]])
        first = np.searchsorted(self.move_of_step, np.arange(self.moves))
        return starts[first]


class Predictor:
    """Rollouts of one vessel in one (model) environment, plus their sensitivities."""

    def __init__(self, vessel: Vessel, env: Environment) -> None:
        self.vessel = vessel
        self.env = env
        self._c = _pack(vessel, env)
        tab = wind_table(vessel)
        self._kx = np.ascontiguousarray(tab.kx_arr, dtype=float)
        self._ky = np.ascontiguousarray(tab.ky_arr, dtype=float)
        self._kn = np.ascontiguousarray(tab.kn_arr, dtype=float)
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) both rollouts now, not in the first step."""
        hz = Horizon.uniform(1, 0.1, 1)
        s0 = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        one = np.ones(1)
        self.roll_sens(s0, 0.0, 0.0, one, 0.0 * one, hz, np.zeros(5))

    def roll(self, s0: NDArray[np.float64], n0: float, d0: float, n_moves: NDArray[np.float64],
             d_moves: NDArray[np.float64], hz: Horizon, bias: NDArray[np.float64]
             ) -> NDArray[np.float64]:
        """(steps + 1, 6) array of (u, v, psi, x, y, r): the start, then after each step."""
        out = np.empty((hz.steps + 1, 6))
        n_moves = np.ascontiguousarray(n_moves, dtype=float)
        d_moves = np.ascontiguousarray(d_moves, dtype=float)
        _roll(self._c, self._kx, self._ky, self._kn, s0, float(n0), float(d0), n_moves, d_moves,
              hz.move_of_step, hz.step_s, hz.substeps, bias, out)
        return out

    def roll_sens(self, s0: NDArray[np.float64], n0: float, d0: float,
                  n_moves: NDArray[np.float64], d_moves: NDArray[np.float64], hz: Horizon,
                  bias: NDArray[np.float64], n_sens: bool = True
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The rollout and its exact sensitivities, (K, steps + 1, 6) for K = N_n + N_δ moves;
        with ``n_sens`` False the n moves' rows are zero (the caller takes them otherwise)."""
        n_moves = np.ascontiguousarray(n_moves, dtype=float)
        d_moves = np.ascontiguousarray(d_moves, dtype=float)
        out = np.empty((hz.steps + 1, 6))
        k = n_moves.size + d_moves.size
        sens = np.empty((k, hz.steps + 1, 6)) if n_sens else np.zeros((k, hz.steps + 1, 6))
        _roll_sens(self._c, self._kx, self._ky, self._kn, s0, float(n0), float(d0), n_moves,
                   d_moves, hz.move_of_step, hz.step_s, hz.substeps, bias,
                   0 if n_sens else n_moves.size, out, sens)
        return out, sens

