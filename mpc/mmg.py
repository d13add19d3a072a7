"""3-DOF MMG standard model (Yasukawa & Yoshimura 2015) as a pure function.

State ``[u, v, r, x, y, psi]``: u surge and v sway (starboard positive) of the midship through
the ground (m/s), r yaw rate (rad/s, positive turning to starboard), x north and y east of the
midship (m), psi heading (rad, clockwise from north). Controls: n_rps propeller rev/s, delta_rad
rudder angle. Rudder sign (Yasukawa 2015 Fig. 1): positive δ = trailing edge to starboard,
which gives a negative (port) rudder force at the stern, a positive yaw moment N_R, r > 0 and
a turn to starboard (heading increases).

The force model is written once (``_derivs``) over an array namespace: ``SCALAR`` (math on
floats, ~µs for one state) or ``ARRAY`` (numpy on a batch). Hull, propeller and rudder forces
act on the velocity relative to the water; kinematics use the ground velocity; wind acts on
the velocity relative to the air (see mpc.environment).

Low-speed guard: v' = v/U and r' = rL/U use U_eff = max(U, U_FLOOR_FN·√(gL)) so that U → 0
never divides by zero; the MMG polynomials are not valid near U = 0 anyway (docs/ship-model.md).

Astern (n < 0): the MMG standard covers n ≥ 0 only. A propeller turning astern gives
T = −r_A · T_ahead(|n|, −u_P), r_A = K_T,astern(0)/K_T(0) (``Vessel.kt_astern_ratio``): the
ahead curve mirrored in flow and rotation and scaled to the astern bollard coefficient. With
the ship still moving ahead (second quadrant, u_P > 0) the mirrored inflow is clamped to zero,
so the astern thrust keeps its bollard value ρ D⁴ K_T,astern(0) n² whatever the speed: the
simplification of IMO MSC/Circ.1053 (2002) Annex App. 3 §3.2 (astern thrust constant, equal to
the thrust with the ship dead in the water), the J-independent X_P = ρ n² D⁴ C_3 branch of the
Japanese low-speed MMG models. Thrust is continuous at n = 0 and non-decreasing in n at fixed
u. With n < 0 the rudder gets no propeller race: u_R = ε u_P, the hull-wake inflow
(Yasukawa 2015 Eq. 23-24 with the race term dropped; see docs/ship-model.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mpc.environment import ARRAY, CALM, SCALAR, Environment, WindTable, wind_loads, wind_table
from mpc.vessel import Vessel

__all__ = [
    "G_MPS2",
    "PACKED_HULL_PROPELLER_RUDDER",
    "U_FLOOR_FN",
    "derivatives",
    "forces",
    "model_constants",
    "packed_model_constants",
    "propeller_thrust_torque",
]

G_MPS2 = 9.81
U_FLOOR_FN = 0.005  # U floor as a Froude number: 0.005 √(gL) (4 cm/s for a 7 m model)


class _Consts:
    """Dimensional constants of one vessel, computed once and cached on the instance."""

    __slots__ = (
        "a_h",
        "astern",
        "d_p",
        "det_inv",
        "eps",
        "eta",
        "f_n_k",
        "gam_m",
        "gam_p",
        "has_kq",
        "hnl",
        "hull_n",
        "hull_x",
        "hull_y",
        "hxl",
        "j_max",
        "k0",
        "k1",
        "k2",
        "kappa",
        "l",
        "l_r",
        "m11",
        "m22",
        "m23",
        "m33",
        "m_xg",
        "n_prop",
        "one_m_tp",
        "one_m_tr",
        "one_p_ah",
        "q0",
        "q1",
        "q2",
        "rho_d4",
        "rho_d5",
        "slip_k",
        "u_floor",
        "w_p0",
        "wind",
        "x_p",
        "xr_ah_xh",
    )

    def __init__(self, v: Vessel) -> None:
        rho = v.rho_kg_m3
        L = v.lpp_m
        d = v.draft_m
        m = v.mass_kg
        # Added masses and inertia, Yasukawa 2015 Eq. 5 and I_zG = m (k_zz L)².
        mx = v.mx_nd * 0.5 * rho * L * L * d
        my = v.my_nd * 0.5 * rho * L * L * d
        jz = v.jz_nd * 0.5 * rho * L**4 * d
        izg = m * (v.kzz_over_lpp * L) ** 2
        self.l = L
        self.m11 = m + mx
        self.m22 = m + my
        self.m23 = v.x_g_m * m
        self.m33 = izg + v.x_g_m**2 * m + jz
        self.det_inv = 1.0 / (self.m22 * self.m33 - self.m23 * self.m23)
        self.m_xg = v.x_g_m * m
        self.hxl = 0.5 * rho * L * d  # ½ρLd (Eq. 7)
        self.hnl = 0.5 * rho * L * L * d  # ½ρL²d
        self.hull_x = (v.r0_nd, v.xvv_nd, v.xvr_nd, v.xrr_nd, v.xvvvv_nd)
        self.hull_y = (v.yv_nd, v.yr_nd, v.yvvv_nd, v.yvvr_nd, v.yvrr_nd, v.yrrr_nd)
        self.hull_n = (v.nv_nd, v.nr_nd, v.nvvv_nd, v.nvvr_nd, v.nvrr_nd, v.nrrr_nd)
        # Propeller, Eq. 10-15.
        dp = v.prop_diameter_m
        self.d_p = dp
        self.n_prop = float(v.n_propellers)
        self.one_m_tp = 1.0 - v.t_p
        self.w_p0 = v.w_p0
        self.x_p = v.x_p_nd
        self.k0, self.k1, self.k2 = v.kt_k0, v.kt_k1, v.kt_k2
        self.astern = v.kt_astern_ratio  # K_T,astern(0) / K_T(0), module docstring
        self.j_max = min(v.kt_j_max, 10.0)
        self.rho_d4 = rho * dp**4
        self.rho_d5 = rho * dp**5
        self.has_kq = v.kq_k0 is not None
        self.q0 = v.kq_k0 or 0.0
        self.q1 = v.kq_k1 or 0.0
        self.q2 = v.kq_k2 or 0.0
        self.slip_k = 8.0 / (math.pi * rho * dp * dp)  # 8 T/(πρD²) = 8 K_T n² D²/π
        # Rudder, Eq. 17-26.
        self.eta = min(dp / v.rudder_span_m, 1.0)
        self.eps = v.epsilon
        self.kappa = v.kappa
        self.l_r = v.l_r_nd
        self.gam_m = v.gamma_r_minus
        self.gam_p = v.gamma_r_plus
        self.f_n_k = 0.5 * rho * v.rudder_area_m2 * v.f_alpha * v.n_rudders
        self.one_m_tr = 1.0 - v.t_r
        self.one_p_ah = 1.0 + v.a_h
        self.a_h = v.a_h
        self.xr_ah_xh = (v.x_r_nd + v.a_h * v.x_h_nd) * L
        self.u_floor = U_FLOOR_FN * math.sqrt(G_MPS2 * L)
        self.wind: WindTable = wind_table(v)


def _consts(vessel: Vessel) -> _Consts:
    """The vessel's model constants, worked out once per vessel."""
    return vessel.derived("_mmg_consts", lambda: _Consts(vessel))


def model_constants(vessel: Vessel) -> _Consts:
    """The vessel's MMG constants, as the model's equations use them (for compiled rollouts)."""
    return _consts(vessel)


PACKED_HULL_PROPELLER_RUDDER = 49
"""Length of `packed_model_constants`: the compiled models' constant vectors start with it."""


def packed_model_constants(vessel: Vessel) -> Any:
    """The hull, propeller and rudder constants of `model_constants` as one float vector, in
    the order the compiled models index them (their indices _L … _UFL: mpc.prediction,
    mpc.mmg_compiled); each appends its own (current, wind, actuator limits, K_Q)."""
    c = _consts(vessel)
    return np.array([
        c.l, c.m11, c.m22, c.m23, c.m33, c.det_inv, c.m_xg, c.hxl, c.hnl,
        *c.hull_x, *c.hull_y, *c.hull_n,
        c.d_p, c.n_prop, c.one_m_tp, c.w_p0, c.x_p, c.k0, c.k1, c.k2, c.astern, c.j_max,
        c.rho_d4, c.slip_k,
        c.eta, c.eps, c.kappa, c.l_r, c.gam_m, c.gam_p, c.f_n_k, c.one_m_tr, c.one_p_ah,
        c.xr_ah_xh, c.u_floor,
    ], dtype=float)


def _curve(xp: Any, c: _Consts, u_in: Any, n_abs: Any, q: tuple[float, float, float],
           scale: float) -> Any:
    """scale·(q0 n² + q1 n J' + q2 J'²) for n ≥ 0, J' = nJ = u_in/D clamped to [0, J_max n].

    Multiplied out so that n = 0 never divides; the clamp keeps K_T ≥ 0 (the "propeller trap"
    of paper-notes: extrapolated K_T would make thrust fall as n rises from 0).
    """
    jn = xp.minimum(xp.maximum(u_in / c.d_p, 0.0), c.j_max * n_abs)
    return scale * (q[0] * n_abs * n_abs + q[1] * n_abs * jn + q[2] * jn * jn)


def _thrust(xp: Any, c: _Consts, u_p: Any, n: Any) -> Any:
    """Thrust of one propeller (N) for inflow u_P and rev/s n of either sign.

    n ≥ 0: Yasukawa 2015 Eq. 10-12. n < 0: −r_A T_ahead(|n|, −u_P), the mirrored ahead curve
    scaled to the astern bollard coefficient (module docstring): second quadrant (u_P > 0)
    at the constant bollard coefficient, third quadrant (u_P < 0) falling with |u_P| like the
    ahead curve. Exactly 0 at n = 0; non-decreasing in n at fixed u_P.
    """
    kt = (c.k0, c.k1, c.k2)
    if not xp.is_array:  # one branch only on the scalar fast path
        if n >= 0.0:
            return max(_curve(xp, c, u_p, n, kt, c.rho_d4), 0.0)  # (round-off at J_max)
        return -c.astern * max(_curve(xp, c, -u_p, -n, kt, c.rho_d4), 0.0)
    ahead = xp.maximum(_curve(xp, c, u_p, xp.maximum(n, 0.0), kt, c.rho_d4), 0.0)
    astern = xp.maximum(_curve(xp, c, -u_p, xp.maximum(-n, 0.0), kt, c.rho_d4), 0.0)
    return ahead - c.astern * astern


def _torque(xp: Any, c: _Consts, u_p: Any, n: Any) -> Any:
    """Shaft torque of one propeller (N·m), the same four-quadrant rule as ``_thrust``.

    Astern the K_Q curve is scaled by the same r_A (an assumption, docs/ship-model.md), so the
    shaft power 2π n Q stays ≥ 0 and continuous at n = 0.
    """
    kq = (c.q0, c.q1, c.q2)
    ahead = _curve(xp, c, u_p, xp.maximum(n, 0.0), kq, c.rho_d5)
    astern = _curve(xp, c, -u_p, xp.maximum(-n, 0.0), kq, c.rho_d5)
    return ahead - c.astern * astern


def _forces(xp: Any, c: _Consts, u_r: Any, v_r: Any, r: Any, n: Any, delta: Any) -> tuple[
        Any, Any, Any, Any]:
    """Hull + propeller + rudder forces on water-relative velocity; also returns thrust T."""
    sqrt = xp.sqrt
    L = c.l
    U = sqrt(u_r * u_r + v_r * v_r)
    U_eff = xp.maximum(U, c.u_floor)  # low-speed floor: no division by zero at U → 0
    v_nd = v_r / U_eff  # v'_m, Eq. 7
    r_nd = r * L / U_eff  # r'
    U2 = U_eff * U_eff
    # Hull, Yasukawa 2015 Eq. 8 (resistance written -R'0 u|u| so that it opposes the motion
    # astern too, e.g. a hull drifting with a current; identical to -R'0 U² for u > 0, v = 0).
    r0, xvv, xvr, xrr, xvvvv = c.hull_x
    v2 = v_nd * v_nd
    r2 = r_nd * r_nd
    vr = v_nd * r_nd
    x_h = c.hxl * (-r0 * u_r * xp.abs(u_r) + U2 * (xvv * v2 + xvr * vr + xrr * r2
                                                  + xvvvv * v2 * v2))
    yv, yr, yvvv, yvvr, yvrr, yrrr = c.hull_y
    y_h = c.hxl * U2 * (yv * v_nd + yr * r_nd + yvvv * v2 * v_nd + yvvr * v2 * r_nd
                        + yvrr * v_nd * r2 + yrrr * r2 * r_nd)
    nv, nr, nvvv, nvvr, nvrr, nrrr = c.hull_n
    n_h = c.hnl * U2 * (nv * v_nd + nr * r_nd + nvvv * v2 * v_nd + nvvr * v2 * r_nd
                        + nvrr * v_nd * r2 + nrrr * r2 * r_nd)
    # Drift angle at midship β = asin(-v'/…) (|v_nd| ≤ 1 because U_eff ≥ |v|).
    beta = xp.asin(-v_nd)
    # Propeller, Eq. 10-14 with w_P = w_P0 exp(-4 β_P²), β_P = β - x'_P r'.
    beta_p = beta - c.x_p * r_nd
    w_p = c.w_p0 * xp.exp(-4.0 * beta_p * beta_p)
    u_p = (1.0 - w_p) * u_r  # inflow to the propeller
    thrust = _thrust(xp, c, u_p, n)  # one propeller, < 0 going astern
    x_p = c.one_m_tp * c.n_prop * thrust  # Eq. 9 (astern too: the MMG form is kept)
    # Rudder inflow, Eq. 23-24, multiplied out: u_P √(1 + 8K_T/(πJ²)) = √(u_P² + 8T/(πρD²)).
    # Only ahead thrust accelerates the flow over the rudder: with the propeller astern
    # (T < 0) the race goes forward, slip = u_P and u_R = ε u_P (hull wake only).
    u_p_pos = xp.maximum(u_p, 0.0)
    t_race = xp.maximum(thrust, 0.0)
    slip = u_p_pos + c.kappa * (sqrt(u_p_pos * u_p_pos + c.slip_k * t_race) - u_p_pos)
    u_rud = c.eps * xp.where(
        u_p >= 0.0,
        sqrt(c.eta * slip * slip + (1.0 - c.eta) * u_p_pos * u_p_pos),
        u_p,  # flow from astern: no propeller race over the rudder
    )
    beta_r = beta - c.l_r * r_nd  # Eq. 26
    gamma_r = xp.where(beta_r < 0.0, c.gam_m, c.gam_p)
    v_rud = U * gamma_r * beta_r  # Eq. 25
    alpha_r = delta - xp.atan2(v_rud, u_rud)  # Eq. 22
    f_n = c.f_n_k * (u_rud * u_rud + v_rud * v_rud) * xp.sin(alpha_r)  # Eq. 21
    sin_d = xp.sin(delta)
    cos_d = xp.cos(delta)
    x_r = -c.one_m_tr * f_n * sin_d  # Eq. 18
    y_r = -c.one_p_ah * f_n * cos_d  # Eq. 19
    n_r = -c.xr_ah_xh * f_n * cos_d  # Eq. 20
    return x_h + x_p + x_r, y_h + y_r, n_h + n_r, thrust


def _derivs(xp: Any, c: _Consts, env: Environment, u: Any, v: Any, r: Any, psi: Any,
            n: Any, delta: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
    """State derivative (u̇, v̇, ṙ, ẋ, ẏ, ψ̇) for ground velocities u, v (Yasukawa 2015 Eq. 4)."""
    cos_psi = xp.cos(psi)
    sin_psi = xp.sin(psi)
    # Current: body-frame components of a uniform earth-fixed current (Fossen 2011, Ch. 8.3).
    if env.current_speed_mps != 0.0:
        cn, ce = env.current_ne_mps()
        u_c = cn * cos_psi + ce * sin_psi
        v_c = -cn * sin_psi + ce * cos_psi
        u_r = u - u_c
        v_r = v - v_c
    else:
        u_c = v_c = 0.0
        u_r, v_r = u, v
    x_f, y_f, n_f, _ = _forces(xp, c, u_r, v_r, r, n, delta)
    wn, we = env.wind_ne_mps() if env.wind_speed_mps != 0.0 else (0.0, 0.0)
    x_a, y_a, n_a = wind_loads(xp, c.wind, u, v, cos_psi, sin_psi, wn, we)
    x_f = x_f + x_a
    y_f = y_f + y_a
    n_f = n_f + n_a
    # Motion equations about midship in water-relative velocity (Eq. 4, Fossen Property 8.1):
    # (m+m_x)u̇ - (m+m_y)v r - x_G m r² = X
    # (m+m_y)v̇ + x_G m ṙ = Y - (m+m_x) u r
    # x_G m v̇ + (I_zG + x_G² m + J_z) ṙ = N - x_G m u r
    du_r = (x_f + c.m22 * v_r * r + c.m_xg * r * r) / c.m11
    b_y = y_f - c.m11 * u_r * r
    b_n = n_f - c.m_xg * u_r * r
    dv_r = (c.m33 * b_y - c.m23 * b_n) * c.det_inv
    dr = (c.m22 * b_n - c.m23 * b_y) * c.det_inv
    # Ground velocity rates: u̇ = u̇_r + r v_c, v̇ = v̇_r - r u_c (constant earth-fixed current).
    du = du_r + r * v_c
    dv = dv_r - r * u_c
    # NED kinematics of the midship.
    dx = u * cos_psi - v * sin_psi
    dy = u * sin_psi + v * cos_psi
    return du, dv, dr, dx, dy, r


def derivatives(state: np.ndarray, n_rps: Any, delta_rad: Any, vessel: Vessel,
                env: Environment = CALM) -> np.ndarray:
    """d/dt [u, v, r, x, y, psi] for one state (shape (6,)) or a batch (shape (B, 6))."""
    state = np.asarray(state, dtype=float)
    c = _consts(vessel)
    if state.ndim == 1:
        u, v, r, _, _, psi = state.tolist()
        return np.array(_derivs(SCALAR, c, env, u, v, r, psi, float(n_rps), float(delta_rad)))
    if state.ndim != 2 or state.shape[1] != 6:
        raise ValueError(f"state must have shape (6,) or (B, 6), got {state.shape}")
    out = np.empty_like(state)
    n_arr = np.broadcast_to(np.asarray(n_rps, dtype=float), state.shape[:1])
    d_arr = np.broadcast_to(np.asarray(delta_rad, dtype=float), state.shape[:1])
    res = _derivs(ARRAY, c, env, state[:, 0], state[:, 1], state[:, 2], state[:, 5],
                  n_arr, d_arr)
    for k in range(6):
        out[:, k] = res[k]
    return out


def derivs_tuple(u: float, v: float, r: float, psi: float, n_rps: float, delta_rad: float,
                 vessel: Vessel, env: Environment = CALM) -> tuple[float, ...]:
    """Scalar fast path for integrators: the derivative as a tuple of six floats."""
    return _derivs(SCALAR, _consts(vessel), env, u, v, r, psi, n_rps, delta_rad)


def forces(u_mps: float, v_mps: float, r_rad_s: float, n_rps: float, delta_rad: float,
           vessel: Vessel) -> tuple[float, float, float]:
    """Hull + propeller + rudder (X N, Y N, N N·m) for velocities through the water."""
    x_f, y_f, n_f, _ = _forces(SCALAR, _consts(vessel), float(u_mps), float(v_mps),
                               float(r_rad_s), float(n_rps), float(delta_rad))
    return x_f, y_f, n_f


def propeller_thrust_torque(u: Any, v: Any, r: Any, n_rps: Any,
                            vessel: Vessel) -> tuple[Any, Any | None]:
    """Total thrust (N) and shaft torque (N·m, None without a K_Q fit) of all propellers.

    u, v, r are velocities through the water (m/s, rad/s); n_rps < 0 turns astern (thrust and
    torque < 0). Works on floats and arrays.
    """
    c = _consts(vessel)
    is_arr = any(isinstance(a, np.ndarray) for a in (u, v, r, n_rps))
    xp = ARRAY if is_arr else SCALAR
    if not is_arr:
        u, v, r, n_rps = float(u), float(v), float(r), float(n_rps)
    U_eff = xp.maximum(xp.sqrt(u * u + v * v), c.u_floor)
    beta = xp.asin(-v / U_eff)
    beta_p = beta - c.x_p * r * c.l / U_eff
    u_p = (1.0 - c.w_p0 * xp.exp(-4.0 * beta_p * beta_p)) * u
    thrust = c.n_prop * _thrust(xp, c, u_p, n_rps)
    if not c.has_kq:
        return thrust, None
    return thrust, c.n_prop * _torque(xp, c, u_p, n_rps)
