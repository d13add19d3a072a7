"""One RK4 step of the MMG model for one ship, compiled: the plant's integrator.

The same equations as ``mpc.mmg._derivs`` on the ``SCALAR`` namespace (hull, propeller and
rudder in ``_forces``, ``mpc.environment.wind_loads``' scalar branch) and the same RK4 as
``mpc.integrate._rk4_scalar``, written once more as a numba-compiled function, operation for
operation in the same order (no fast-math, so no reassociation and no fused multiply-adds)
and with the same library calls (libm's sin, cos, exp, asin, atan2; sqrt), so a step gives
the interpreted step's floats to the bit. Python's ``max(a, b)`` / ``min(a, b)`` are spelt
out as the comparisons they make. ``tests/mpc/test_mmg_compiled.py`` holds the two equal.

`CompiledMmg` packs one vessel's constants (``mpc.mmg.model_constants``) and one
environment's wind and current into float arrays once; its ``rk4_step`` (the plant's step)
``derivs`` (the steady-running tables' bisections) and ``thrust_torque`` (the plant's shaft
power) are then single compiled calls (about 2 µs and 1 µs, against ~40 µs and ~10 µs
interpreted).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mpc.environment import Environment
from mpc.mmg import PACKED_HULL_PROPELLER_RUDDER, model_constants, packed_model_constants
from mpc.vessel import Vessel

__all__ = ["CompiledMmg"]

# Indices into the packed constant vector.
(_L, _M11, _M22, _M23, _M33, _DET, _MXG, _HXL, _HNL,
 _R0, _XVV, _XVR, _XRR, _XVVVV,
 _YV, _YR, _YVVV, _YVVR, _YVRR, _YRRR,
 _NV, _NR, _NVVV, _NVVR, _NVRR, _NRRR,
 _DP, _NPROP, _OMTP, _WP0, _XP, _K0, _K1, _K2, _AST, _JMAX, _RD4, _SLIPK,
 _ETA, _EPS, _KAPPA, _LR, _GM, _GP, _FNK, _OMTR, _OPAH, _XRAH, _UFL,
 _HAS_CUR, _CN, _CE, _WN, _WE, _HAS_KQ, _Q0, _Q1, _Q2, _RD5, _NCONST) = range(60)
assert _UFL + 1 == PACKED_HULL_PROPELLER_RUDDER  # the shared part of the vector

_STEP_RAD = math.radians(10.0)
"""Spacing of the wind table's nodes (mpc.environment._STEP_RAD)."""


@njit(cache=True, inline="always")
def _py_max(a, b):
    """Python's max(a, b): b only if b > a."""
    return b if b > a else a


@njit(cache=True, inline="always")
def _py_min(a, b):
    """Python's min(a, b): b only if b < a."""
    return b if b < a else a


@njit(cache=True, inline="always")
def _curve(c, u_in, n_abs, scale):
    """mmg._curve with the K_T coefficients."""
    jn = _py_min(_py_max(u_in / c[_DP], 0.0), c[_JMAX] * n_abs)
    return scale * (c[_K0] * n_abs * n_abs + c[_K1] * n_abs * jn + c[_K2] * jn * jn)


@njit(cache=True, inline="always")
def _curve_q(c, u_in, n_abs):
    """mmg._curve with the K_Q coefficients."""
    jn = _py_min(_py_max(u_in / c[_DP], 0.0), c[_JMAX] * n_abs)
    return c[_RD5] * (c[_Q0] * n_abs * n_abs + c[_Q1] * n_abs * jn + c[_Q2] * jn * jn)


@njit(cache=True)
def _thrust_torque(c, u, v, r, n):
    """mmg.propeller_thrust_torque on floats: (total thrust, total torque; nan without K_Q)."""
    U_eff = _py_max(math.sqrt(u * u + v * v), c[_UFL])
    beta = math.asin(-v / U_eff)
    beta_p = beta - c[_XP] * r * c[_L] / U_eff
    u_p = (1.0 - c[_WP0] * math.exp(-4.0 * beta_p * beta_p)) * u
    if n >= 0.0:
        one = _py_max(_curve(c, u_p, n, c[_RD4]), 0.0)
    else:
        one = -c[_AST] * _py_max(_curve(c, -u_p, -n, c[_RD4]), 0.0)
    thrust = c[_NPROP] * one
    if c[_HAS_KQ] == 0.0:
        return thrust, math.nan
    ahead = _curve_q(c, u_p, _py_max(n, 0.0))
    astern = _curve_q(c, -u_p, _py_max(-n, 0.0))
    return thrust, c[_NPROP] * (ahead - c[_AST] * astern)


@njit(cache=True)
def _derivs(c, kx, ky, kn, u, v, r, psi, n, delta):
    """mmg._derivs(SCALAR, ...): (u̇, v̇, ṙ, ẋ, ẏ, ψ̇)."""
    cos_psi = math.cos(psi)
    sin_psi = math.sin(psi)
    if c[_HAS_CUR] != 0.0:
        cn = c[_CN]
        ce = c[_CE]
        u_c = cn * cos_psi + ce * sin_psi
        v_c = -cn * sin_psi + ce * cos_psi
        u_r = u - u_c
        v_r = v - v_c
    else:
        u_c = 0.0
        v_c = 0.0
        u_r = u
        v_r = v
    # _forces
    L = c[_L]
    U = math.sqrt(u_r * u_r + v_r * v_r)
    U_eff = _py_max(U, c[_UFL])
    v_nd = v_r / U_eff
    r_nd = r * L / U_eff
    U2 = U_eff * U_eff
    v2 = v_nd * v_nd
    r2 = r_nd * r_nd
    vr = v_nd * r_nd
    x_h = c[_HXL] * (-c[_R0] * u_r * abs(u_r) + U2 * (c[_XVV] * v2 + c[_XVR] * vr
                                                     + c[_XRR] * r2 + c[_XVVVV] * v2 * v2))
    y_h = c[_HXL] * U2 * (c[_YV] * v_nd + c[_YR] * r_nd + c[_YVVV] * v2 * v_nd
                          + c[_YVVR] * v2 * r_nd + c[_YVRR] * v_nd * r2 + c[_YRRR] * r2 * r_nd)
    n_h = c[_HNL] * U2 * (c[_NV] * v_nd + c[_NR] * r_nd + c[_NVVV] * v2 * v_nd
                          + c[_NVVR] * v2 * r_nd + c[_NVRR] * v_nd * r2 + c[_NRRR] * r2 * r_nd)
    beta = math.asin(-v_nd)
    beta_p = beta - c[_XP] * r_nd
    w_p = c[_WP0] * math.exp(-4.0 * beta_p * beta_p)
    u_p = (1.0 - w_p) * u_r
    if n >= 0.0:
        thrust = _py_max(_curve(c, u_p, n, c[_RD4]), 0.0)
    else:
        thrust = -c[_AST] * _py_max(_curve(c, -u_p, -n, c[_RD4]), 0.0)
    x_p = c[_OMTP] * c[_NPROP] * thrust
    u_p_pos = _py_max(u_p, 0.0)
    t_race = _py_max(thrust, 0.0)
    slip = u_p_pos + c[_KAPPA] * (math.sqrt(u_p_pos * u_p_pos + c[_SLIPK] * t_race) - u_p_pos)
    if u_p >= 0.0:
        u_rud = c[_EPS] * math.sqrt(c[_ETA] * slip * slip
                                    + (1.0 - c[_ETA]) * u_p_pos * u_p_pos)
    else:
        u_rud = c[_EPS] * u_p
    beta_r = beta - c[_LR] * r_nd
    gamma_r = c[_GM] if beta_r < 0.0 else c[_GP]
    v_rud = U * gamma_r * beta_r
    alpha_r = delta - math.atan2(v_rud, u_rud)
    f_n = c[_FNK] * (u_rud * u_rud + v_rud * v_rud) * math.sin(alpha_r)
    sin_d = math.sin(delta)
    cos_d = math.cos(delta)
    x_r = -c[_OMTR] * f_n * sin_d
    y_r = -c[_OPAH] * f_n * cos_d
    n_r = -c[_XRAH] * f_n * cos_d
    x_f = x_h + x_p + x_r
    y_f = y_h + y_r
    n_f = n_h + n_r
    # wind_loads, scalar branch
    wn = c[_WN]
    we = c[_WE]
    uw = wn * cos_psi + we * sin_psi
    vw = -wn * sin_psi + we * cos_psi
    u_rel = u - uw
    v_rel = v - vw
    speed2 = u_rel * u_rel + v_rel * v_rel
    gamma = math.atan2(v_rel, u_rel)
    side = math.copysign(1.0, gamma)
    g = abs(gamma)
    nodes = kx.size
    pos = g / _STEP_RAD
    i = _py_min(int(pos), nodes - 2) if pos < nodes else nodes - 2
    f = pos - i
    cx = kx[i] + f * (kx[i + 1] - kx[i])
    cy = ky[i] + f * (ky[i + 1] - ky[i])
    cnw = kn[i] + f * (kn[i + 1] - kn[i])
    x_f = x_f + speed2 * cx
    y_f = y_f + -side * speed2 * cy
    n_f = n_f + -side * speed2 * cnw
    du_r = (x_f + c[_M22] * v_r * r + c[_MXG] * r * r) / c[_M11]
    b_y = y_f - c[_M11] * u_r * r
    b_n = n_f - c[_MXG] * u_r * r
    dv_r = (c[_M33] * b_y - c[_M23] * b_n) * c[_DET]
    dr = (c[_M22] * b_n - c[_M23] * b_y) * c[_DET]
    du = du_r + r * v_c
    dv = dv_r - r * u_c
    dx = u * cos_psi - v * sin_psi
    dy = u * sin_psi + v * cos_psi
    return du, dv, dr, dx, dy, r


@njit(cache=True)
def _rk4(c, kx, ky, kn, u, v, r, x, y, psi, n, delta, dt):
    """integrate._rk4_scalar: one RK4 step with n and δ held."""
    h = 0.5 * dt
    a0, a1, a2, a3, a4, a5 = _derivs(c, kx, ky, kn, u, v, r, psi, n, delta)
    b0, b1, b2, b3, b4, b5 = _derivs(c, kx, ky, kn, u + h * a0, v + h * a1, r + h * a2,
                                     psi + h * a5, n, delta)
    c0, c1, c2, c3, c4, c5 = _derivs(c, kx, ky, kn, u + h * b0, v + h * b1, r + h * b2,
                                     psi + h * b5, n, delta)
    d0, d1, d2, d3, d4, d5 = _derivs(c, kx, ky, kn, u + dt * c0, v + dt * c1, r + dt * c2,
                                     psi + dt * c5, n, delta)
    s = dt / 6.0
    return (u + s * (a0 + 2.0 * b0 + 2.0 * c0 + d0),
            v + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
            r + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2),
            x + s * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
            y + s * (a4 + 2.0 * b4 + 2.0 * c4 + d4),
            psi + s * (a5 + 2.0 * b5 + 2.0 * c5 + d5))


def _pack(vessel: Vessel, env: Environment) -> NDArray[np.float64]:
    """The constant vector of one vessel in one environment."""
    c = model_constants(vessel)
    p = np.zeros(_NCONST)
    p[:_UFL + 1] = packed_model_constants(vessel)
    if env.current_speed_mps != 0.0:  # as _derivs: no current terms at all without one
        p[_HAS_CUR] = 1.0
        p[[_CN, _CE]] = env.current_ne_mps()
    if env.wind_speed_mps != 0.0:
        p[[_WN, _WE]] = env.wind_ne_mps()
    p[[_HAS_KQ, _Q0, _Q1, _Q2, _RD5]] = (1.0 if c.has_kq else 0.0), c.q0, c.q1, c.q2, c.rho_d5
    return p


class CompiledMmg:
    """One vessel in one environment: ``rk4_step`` as ``mpc.integrate.rk4_step`` on one state."""

    def __init__(self, vessel: Vessel, env: Environment) -> None:
        self.vessel = vessel
        self.env = env
        self._c = _pack(vessel, env)
        table = model_constants(vessel).wind
        self._kx = np.array(table.kx, dtype=float)
        self._ky = np.array(table.ky, dtype=float)
        self._kn = np.array(table.kn, dtype=float)

    @classmethod
    def calm(cls, vessel: Vessel) -> CompiledMmg:
        """The vessel in calm water (one per vessel)."""
        return vessel.derived("_compiled_mmg_calm", lambda: cls(vessel, Environment()))

    def derivs(self, u: float, v: float, r: float, psi: float, n_rps: float,
               delta_rad: float) -> tuple[float, float, float, float, float, float]:
        """(u̇, v̇, ṙ, ẋ, ẏ, ψ̇): mpc.mmg.derivs_tuple."""
        return _derivs(self._c, self._kx, self._ky, self._kn, float(u), float(v), float(r),
                       float(psi), float(n_rps), float(delta_rad))  # type: ignore[no-any-return]

    def thrust_torque(self, u: float, v: float, r: float,
                      n_rps: float) -> tuple[float, float | None]:
        """mpc.mmg.propeller_thrust_torque on floats (velocities through the water)."""
        thrust, torque = _thrust_torque(self._c, float(u), float(v), float(r), float(n_rps))
        return thrust, (torque if self._c[_HAS_KQ] != 0.0 else None)

    def rk4_step(self, state: tuple[float, ...], n_rps: float, delta_rad: float,
                 dt_s: float) -> tuple[float, float, float, float, float, float]:
        """(u, v, r, x, y, ψ) after one RK4 step of ``dt_s`` from ``state`` (six floats)."""
        u, v, r, x, y, psi = state
        return _rk4(self._c, self._kx, self._ky, self._kn, u, v, r, x, y, psi,
                    float(n_rps), float(delta_rad), float(dt_s))  # type: ignore[no-any-return]
