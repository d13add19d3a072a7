"""Adaptive PID baseline: heading PID on the rudder, speed PI (+ feedforward) on the propeller.

The baseline the paper compares BOMPC against, made competent so that the comparison is
fair (docs/evaluation.md, "PID baseline"):

- the SAME guidance as BOMPC: Ψ_h from mpc.guidance.desired_heading, u_h from
  mpc.guidance.desired_speed;
- the SAME actuator limits: box and per-step rate, n ∈ [max(n_min, n(k−1) − Δn_max·T),
  min(n_max, n(k−1) + Δn_max·T)], likewise δ;
- gains designed from the SAME vessel model the MPC uses: a Nomoto first-order fit
  (T ṙ + r = K δ) and a surge step response of the MMG model at the reference speed, then
  pole placement;
- gain scheduling on speed: with the Nomoto scaling K ∝ U, T ∝ 1/U (rudder force ∝ U²), a
  fixed closed-loop bandwidth needs heading gains ∝ (U_ref/U)²;
- anti-windup by conditional integration (the integrator is frozen while the output sits
  on a limit it is pushing against), integrators held in output units so that a gain
  change is bumpless; heading error wrapped to (−π, π]; derivative on the yaw rate minus a
  filtered line-of-sight rate (no derivative kick when the desired heading jumps).

Pure computation: no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np

from mpc.guidance import GuidanceParams, Zone, desired_heading, desired_speed, wrap_pi
from mpc.steady import Braking, steady_propeller_speed
from mpc.types import OwnShip, Setpoint, StepStatus, TargetTrack


@dataclass(frozen=True, slots=True)
class PidGains:
    """PID gains at the reference speed U_ref; a None gain is designed from the vessel model."""

    kp_heading: float | None = None
    """Rudder per heading error (rad/rad)."""
    ki_heading_per_s: float | None = None
    """Rudder per integrated heading error (rad/(rad·s))."""
    kd_heading_s: float | None = None
    """Rudder per yaw-rate error (rad/(rad/s))."""
    kp_speed_rps_per_mps: float | None = None
    ki_speed_rps_per_m: float | None = None
    u_ref_mps: float | None = None
    """Reference speed of the schedule; None: the vessel's service speed."""
    heading_bandwidth_nd: float = 0.7
    """Design ω_n of the heading loop, non-dimensional: ω_n = this · U_ref / L_pp."""
    heading_bandwidth_max_rad_s: float = 0.3
    """Cap on ω_n·T_c (rad): a 1 Hz loop cannot place poles much faster than this."""
    heading_damping: float = 0.9
    heading_integral_ratio: float = 0.1
    """Integral zero at this fraction of ω_n (slow, to trim steady wind/current yaw)."""
    speed_speedup: float = 3.0
    """Speed loop: closed-loop time constant = open-loop surge time constant / this."""
    speed_integral_enabled: bool = True
    feedforward: bool = True
    """Add the calm-water steady propeller speed for u_h (lookup from the model)."""
    schedule_min: float = 0.25
    schedule_max: float = 4.0
    """Clamp on the schedule factor (U_ref/U)²: no infinite gains at rest."""
    # Filter weights w of x_f += w·(x − x_f) per step (1: no filter). Tuned on paper-square
    # (radar target) and paper-sine (RTK target): each halves the actuator travel its noise
    # causes at no measurable cost in range RMS (docs/evaluation.md).
    los_rate_filter: float = 0.15
    """Line-of-sight rate fed forward in the D term (radar fixes make it noisy)."""
    yaw_rate_filter: float = 0.3
    """Measured yaw rate in the D term: the usual derivative filter."""
    speed_filter: float = 0.5
    """Measured surge speed in the speed loop."""
    speed_reference_filter: float = 0.5
    """Desired speed u_h (a 2-DOF prefilter: the target filter's speed is noisy)."""


@dataclass(frozen=True, slots=True)
class PidDesign:
    """What the design step found: the model fits and the resulting gains at U_ref."""

    u_ref_mps: float
    n_ref_rps: float
    nomoto_k_per_s: float
    nomoto_t_s: float
    surge_gain_mps_per_rps: float
    surge_time_constant_s: float
    kp_heading: float
    ki_heading_per_s: float
    kd_heading_s: float
    kp_speed_rps_per_mps: float
    ki_speed_rps_per_m: float
    ff_u_mps: tuple[float, ...]
    ff_n_rps: tuple[float, ...]


# ------------------------------------------------------------------------------------------
# Design from the vessel model
# ------------------------------------------------------------------------------------------


def _calm_env() -> Any:
    from mpc.environment import Environment

    return Environment(0.0, 0.0, 0.0, 0.0)


def _simulate(vessel: Any, state: np.ndarray, n: float, delta: float, dt: float,
              steps: int) -> np.ndarray:
    """States of the controller's model under constant (n, δ): array (steps + 1, 6)."""
    from mpc.integrate import rk4_step

    env = _calm_env()
    out = np.empty((steps + 1, 6))
    out[0] = state
    s = np.asarray(state, dtype=float)
    for k in range(steps):
        s = np.asarray(rk4_step(s, n, delta, dt, vessel, env), dtype=float)
        out[k + 1] = s
    return out


def _first_order_fit(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Final value and 63% rise time of a step response starting at y[0]."""
    y0, y_end = float(y[0]), float(np.mean(y[-max(3, len(y) // 20):]))
    dy = y_end - y0
    if abs(dy) < 1e-12:
        return y_end, float(t[-1])
    frac = (y - y0) / dy
    idx = int(np.argmax(frac >= 1.0 - math.exp(-1.0)))
    return y_end, max(float(t[idx]), float(t[1] - t[0]))


def design_pid(vessel: Any, gains: PidGains | None = None, dt_s: float = 1.0) -> PidDesign:
    """Fit Nomoto K, T and the surge response of the vessel model; place the PID's poles."""
    return _design_pid(vessel, gains or PidGains(), float(dt_s))


@lru_cache(maxsize=32)
def _design_pid(vessel: Any, g: PidGains, dt_s: float) -> PidDesign:
    """design_pid, cached: the design depends only on the (frozen) vessel, gains and T_c."""
    u_ref = float(g.u_ref_mps if g.u_ref_mps is not None else vessel.service_speed_mps)
    lpp = float(vessel.lpp_m)
    time_scale = lpp / u_ref
    n_ref = steady_propeller_speed(vessel, u_ref)
    h = time_scale / 25.0
    steps = int(40 * time_scale / h)
    t = np.arange(steps + 1) * h
    x0 = np.array([u_ref, 0.0, 0.0, 0.0, 0.0, 0.0])
    # Nomoto: a small rudder step keeps the yaw response near linear.
    step_delta = math.radians(5.0)
    turn = _simulate(vessel, x0, n_ref, step_delta, h, steps)
    r_ss, t_nom = _first_order_fit(t, turn[:, 2])
    k_nom = max(r_ss / step_delta, 1e-6)
    # Surge: a 10 % propeller step from steady running.
    dn = 0.1 * n_ref if n_ref > 0 else 0.1 * float(vessel.n_max_rps)
    surge = _simulate(vessel, x0, n_ref + dn, 0.0, h, steps)
    u_ss, tau_u = _first_order_fit(t, surge[:, 0])
    g_u = max((u_ss - u_ref) / dn, 1e-6)

    omega = min(g.heading_bandwidth_nd / time_scale, g.heading_bandwidth_max_rad_s / dt_s)
    kp_h = t_nom * omega**2 / k_nom  # PD pole placement on T ψ'' + ψ' = K δ
    kd_h = max(2.0 * g.heading_damping * omega * t_nom - 1.0, 0.0) / k_nom
    ki_h = kp_h * g.heading_integral_ratio * omega
    # Speed: PI zero on the surge pole, closed-loop τ = τ_u / speedup (but ≥ 3 T_c).
    tau_cl = max(tau_u / g.speed_speedup, 3.0 * dt_s)
    kp_u = tau_u / (g_u * tau_cl)
    ki_u = 1.0 / (g_u * tau_cl) if g.speed_integral_enabled else 0.0

    ff_u = tuple(float(u) for u in np.linspace(0.0, 1.6 * u_ref, 17))
    ff_n = tuple(steady_propeller_speed(vessel, u) for u in ff_u)
    return PidDesign(
        u_ref_mps=u_ref, n_ref_rps=n_ref, nomoto_k_per_s=k_nom, nomoto_t_s=t_nom,
        surge_gain_mps_per_rps=g_u, surge_time_constant_s=tau_u,
        kp_heading=g.kp_heading if g.kp_heading is not None else kp_h,
        ki_heading_per_s=g.ki_heading_per_s if g.ki_heading_per_s is not None else ki_h,
        kd_heading_s=g.kd_heading_s if g.kd_heading_s is not None else kd_h,
        kp_speed_rps_per_mps=(g.kp_speed_rps_per_mps if g.kp_speed_rps_per_mps is not None
                              else kp_u),
        ki_speed_rps_per_m=g.ki_speed_rps_per_m if g.ki_speed_rps_per_m is not None else ki_u,
        ff_u_mps=ff_u, ff_n_rps=ff_n,
    )


# ------------------------------------------------------------------------------------------
# The controller
# ------------------------------------------------------------------------------------------


def rate_box(
    prev: float, lo: float, hi: float, rate_max: float, dt_s: float
) -> tuple[float, float]:
    """Box and per-step rate limits together: [max(lo, prev − rate·T), min(hi, prev + rate·T)]."""
    a = max(lo, prev - rate_max * dt_s)
    b = min(hi, prev + rate_max * dt_s)
    if a > b:  # prev outside the box by more than one step: the box wins
        a = b = hi if prev > hi else lo
    return a, b


class AdaptivePid:
    """Speed-scheduled PID distance-keeping controller on the BOMPC guidance."""

    def __init__(
        self, vessel: Any, zone: Zone, guidance: GuidanceParams | None = None,
        gains: PidGains | None = None, dt_s: float = 1.0, design: PidDesign | None = None,
    ) -> None:
        self.vessel = vessel
        self.zone = zone
        self.guidance = guidance or GuidanceParams()
        self.gains = gains or PidGains()
        self.dt_s = float(dt_s)
        self.design = design or design_pid(vessel, self.gains, self.dt_s)
        self._braking = Braking.of(vessel).decel
        self._ff_u = np.asarray(self.design.ff_u_mps)
        self._ff_n = np.asarray(self.design.ff_n_rps)
        self._i_delta = 0.0
        self._i_n = 0.0
        self._n_cmd = 0.0
        self._delta_cmd = 0.0
        self._psi_h_prev: float | None = None
        self._los_rate = 0.0
        self._failures = 0
        self._r_f: float | None = None
        self._u_f: float | None = None
        self._u_h_f: float | None = None

    @property
    def failures(self) -> int:
        """Consecutive steps held (non-finite inputs or output) up to now; 0 after a good one."""
        return self._failures

    def reset(self, own: OwnShip) -> None:
        """Forget the integrators and start from own ship's current actuator state."""
        self._failures = 0
        self._i_delta = 0.0
        self._n_cmd = float(own.n_rps)
        self._delta_cmd = float(own.delta_rad)
        self._psi_h_prev = None
        self._los_rate = 0.0
        self._r_f = float(own.r_rad_s)
        self._u_f = float(own.u_mps)
        self._u_h_f = None
        # Bumpless start: the speed integrator takes up what the feedforward misses now.
        ff = self._feedforward(own.u_mps)
        self._i_n = self._n_cmd - ff if self.gains.speed_integral_enabled else 0.0

    def schedule(self, u_mps: float) -> float:
        """Gain-schedule factor (U_ref/U)², clamped (rudder effectiveness ∝ U²)."""
        u = max(abs(u_mps), 1e-3)
        s = (self.design.u_ref_mps / u) ** 2
        return min(max(s, self.gains.schedule_min), self.gains.schedule_max)

    def _feedforward(self, u_h: float) -> float:
        if not self.gains.feedforward:
            return 0.0
        return float(np.interp(u_h, self._ff_u, self._ff_n))

    def step(self, own: OwnShip, target: TargetTrack) -> Setpoint:
        """One control period: guidance → heading PID → speed PI → limits."""
        v = self.vessel
        inputs = (own.x_m, own.y_m, own.psi_rad, own.u_mps, own.r_rad_s, target.x_m,
                  target.y_m, target.course_rad, target.speed_mps)
        if not all(math.isfinite(float(x)) for x in inputs):
            self._failures += 1
            return Setpoint(self._n_cmd, self._delta_cmd, StepStatus.HELD)
        t = self.dt_s
        psi_h = float(desired_heading(self.guidance, own.x_m, own.y_m, target.x_m, target.y_m,
                                      target.course_rad))
        u_h_a, rng_a, d_b_a = desired_speed(
            self.guidance, self.zone, own.x_m, own.y_m, own.psi_rad, target.x_m, target.y_m,
            target.course_rad, target.speed_mps, self._braking)
        u_h, rng, d_b = float(u_h_a), float(rng_a), float(d_b_a)

        # Heading loop.
        if self._psi_h_prev is not None:
            # Clamp to the yaw rate full rudder can give (Nomoto K·δ_max): a jump of the
            # desired heading (a target filter reset) must not kick the D term.
            r_max = self.design.nomoto_k_per_s * v.rudder_max_rad
            raw = min(max(wrap_pi(psi_h - self._psi_h_prev) / t, -r_max), r_max)
            self._los_rate = _lowpass(self._los_rate, raw, self.gains.los_rate_filter)
        self._psi_h_prev = psi_h
        g = self.gains
        self._r_f = _lowpass(self._r_f, own.r_rad_s, g.yaw_rate_filter)
        self._u_f = _lowpass(self._u_f, own.u_mps, g.speed_filter)
        r_f, u_f = self._r_f, self._u_f
        e_psi = wrap_pi(psi_h - own.psi_rad)
        s = self.schedule(u_f)
        d = self.design
        kp, ki, kd = s * d.kp_heading, s * d.ki_heading_per_s, s * d.kd_heading_s
        lo, hi = rate_box(self._delta_cmd, -v.rudder_max_rad, v.rudder_max_rad,
                          v.rudder_rate_max_rad_s, t)
        i_new = self._i_delta + ki * e_psi * t
        i_new = min(max(i_new, -v.rudder_max_rad), v.rudder_max_rad)
        unsat = kp * e_psi + kd * (self._los_rate - r_f) + i_new
        if (unsat > hi and e_psi > 0.0) or (unsat < lo and e_psi < 0.0):
            i_new = self._i_delta  # anti-windup: hold the integrator against the limit
            unsat = kp * e_psi + kd * (self._los_rate - r_f) + i_new
        self._i_delta = i_new
        delta = min(max(unsat, lo), hi)

        # Speed loop.
        self._u_h_f = _lowpass(self._u_h_f, u_h, g.speed_reference_filter)
        u_ref = self._u_h_f
        e_u = u_ref - u_f
        n_lo, n_hi = rate_box(self._n_cmd, v.n_min_rps, v.n_max_rps, v.n_rate_max_rps_s, t)
        ff = self._feedforward(u_ref)
        i_n = self._i_n + d.ki_speed_rps_per_m * e_u * t
        n_unsat = ff + d.kp_speed_rps_per_mps * e_u + i_n
        if (n_unsat > n_hi and e_u > 0.0) or (n_unsat < n_lo and e_u < 0.0):
            i_n = self._i_n
            n_unsat = ff + d.kp_speed_rps_per_mps * e_u + i_n
        span = float(v.n_max_rps) - float(v.n_min_rps)
        self._i_n = min(max(i_n, -span), span)
        n = min(max(n_unsat, n_lo), n_hi)
        if not (math.isfinite(n) and math.isfinite(delta)):
            self._failures += 1  # never to the actuators: hold the last command
            return Setpoint(self._n_cmd, self._delta_cmd, StepStatus.HELD)

        self._failures = 0
        self._delta_cmd, self._n_cmd = delta, n
        return Setpoint(
            n_rps=n, delta_rad=delta, status=StepStatus.OK, range_m=rng, d_opt_m=d_b,
            desired_heading_rad=psi_h, desired_speed_mps=u_h,
            detail={"heading_error_rad": e_psi, "speed_error_mps": e_u, "schedule": s,
                    "i_delta_rad": self._i_delta, "i_n_rps": self._i_n},
        )


def _lowpass(prev: float | None, x: float, weight: float) -> float:
    """One step of a first-order filter: prev + weight·(x − prev); the first sample passes."""
    return float(x) if prev is None else prev + weight * (float(x) - prev)


def with_gains(gains: PidGains | None, **overrides: Any) -> PidGains:
    """PidGains with fields replaced by keyword overrides (unknown name → TypeError)."""
    return replace(gains or PidGains(), **overrides)
