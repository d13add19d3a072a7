"""Balanced Objective MPC (BOMPC) for distance keeping, after the paper's Eq. 5-18.

Each step (T_c): roll own ship out over N_P steps with the MMG model (RK4) from the last
command; predict the target (Eq. 4); derive the desired heading and speed along the
horizon (guidance); then solve two box-constrained QPs, one over propeller speed n for
the surge objective (Eq. 10) and one over rudder angle δ for the heading objective (Eq. 17),
each built by linearising the nonlinear rollout about the last command and re-linearised
while that improves the true cost. ``coupling="joint"`` optimises n and δ together in one QP
over the joint rollout instead (beyond the paper; docs/decisions.md). Also beyond the paper:
where the vessel has astern, the propeller's two regimes (AHEAD, ASTERN) are chosen by a
longer look-ahead over braking plans (D20), and the moves pay an L1 travel term (D22).

Problem construction (``_sensitivity``, ``_qp``, ``_bounds``) is kept apart from the solve
(``_solve_qp``, ``_solve_travel``). A failed
or non-finite solve never reaches the actuators: the last safe command is held and flagged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from mpc.actuators import step_actuators
from mpc.environment import Environment
from mpc.guidance import (
    GuidanceParams,
    Zone,
    desired_heading,
    desired_speed,
    wrap_pi,
    wrap_pi_array,
)
from mpc.integrate import IntegrationStepError, check_step, rk4_step
from mpc.steady import SteadySurge, zero_thrust_rps
from mpc.target_filter import TargetPrediction, predict_target
from mpc.types import OwnShip, Setpoint, StepStatus, TargetTrack
from mpc.vessel import Vessel


@dataclass(frozen=True, slots=True)
class BompcParams:
    """Tunables of BOMPC. Weights act on normalised errors (docs/decisions.md D9)."""

    q1: float = 1.0
    """Eq. 10: weight on the surge-speed error, per (error / service speed)²."""
    r1: float = 0.002
    """Eq. 10: weight on the propeller speed itself, per (n / n_max)²."""
    q2: float = 1.0
    """Eq. 17: weight on the heading error, per rad²."""
    r2: float = 0.3
    """Eq. 17: weight on the rudder angle itself, per (δ / δ_max)²."""
    r1_move: float = 10.0
    """Weight on each change of n, per (Δn / n_max)² (move suppression; not the paper's)."""
    r2_move: float = 0.25
    """Weight on each change of δ, per (Δδ / δ_max)² (move suppression; not the paper's)."""
    r1_travel: float = 0.0
    """Weight on each |Δn| / n_max (the propeller's travel, an L1 term; not the paper's)."""
    r2_travel: float = 0.09
    """Weight on each |Δδ| / δ_max (the rudder's travel, an L1 term; not the paper's)."""
    regime_travel_weight: float = 0.03
    """Ahead/astern plans pay this per n_max of propeller travel (Σ|Δn| over the plan, D20)."""
    regime_hysteresis: float = 0.9
    """A switch of propulsion regime must beat staying by this factor (D20)."""
    regime_dwell_steps: int = 6
    """After a switch, the regime is kept at least this many steps (no chattering, D20)."""
    n_p: int = 10
    n_c: int = 1
    h_u: float = 0.3
    """Eq. 8: gain on the last surge prediction error."""
    h_psi: float = 0.3
    """Eq. 15 (corrected to e_pΨ(k-1)): gain on the last heading prediction error."""
    t_c_s: float = 1.0
    coupling: str = "decoupled"
    solver: str = "daqp"
    q_terminal: float = 1.0
    """Weight on the steady speed a held n leads to, against u_h at the horizon's end
    (beyond the paper: a 10 s horizon is far shorter than a ship's surge time constant)."""
    bias_gain: float = 0.1
    """Per-step gain of the surge-disturbance observer (0: the paper's model alone). The
    one-step surge prediction error, over T_c, is an acceleration the model misses (current,
    wind, hull fouling); its filtered value rides along in the rollout (offset-free MPC,
    docs/decisions.md D12)."""
    bias_max_mps2: float = 0.5
    zero_thrust_floor: bool = True
    """Keep n at or above the rev/s where the propeller starts to give thrust (the trap)."""
    sqp_iters_max: int = 3
    sqp_tol: float = 0.05
    """Stop re-linearising when the true cost improves by less than this fraction."""
    n_max_rps: float = math.inf
    """Caps below the vessel file's limits (config, DO_CHANGE_SPEED)."""
    rudder_max_rad: float = math.inf
    n_rate_max_rps_s: float = math.inf
    rudder_rate_max_rad_s: float = math.inf

    def __post_init__(self) -> None:
        if self.n_c < 1 or self.n_p < 1 or self.n_c > self.n_p:
            raise ValueError(f"BOMPC needs 1 ≤ N_C ≤ N_P, got N_C={self.n_c} N_P={self.n_p}")
        if not 0.0 < self.regime_hysteresis <= 1.0:
            raise ValueError(f"regime_hysteresis must be in (0, 1], got {self.regime_hysteresis}")
        if self.coupling not in ("decoupled", "joint"):
            raise ValueError(f"coupling must be 'decoupled' or 'joint', got {self.coupling!r}")
        if min(self.q1, self.r1, self.q2, self.r2, self.r1_move, self.r2_move,
               self.r1_travel, self.r2_travel, self.q_terminal, self.regime_travel_weight,
               self.regime_dwell_steps) < 0.0:
            raise ValueError("BOMPC weights must be ≥ 0")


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


@dataclass(slots=True)
class _Rollout:
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    psi: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]


@dataclass(slots=True)
class _Memory:
    """What BOMPC carries from one step to the next."""

    n_cmd: float
    d_cmd: float
    pred_u1: float = math.nan
    pred_psi1: float = math.nan
    surge_bias_mps2: float = 0.0
    astern: bool = False
    """The propulsion regime: True once switched to ASTERN (D20)."""
    steps: int = 0
    switched_at: int = -1_000_000
    e_pu: float = 0.0
    e_ppsi: float = 0.0
    failures: int = 0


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


def _limits(vessel: Vessel, p: BompcParams, u_mps: float) -> Limits:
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


class Bompc:
    """The BOMPC distance-keeping controller (implements mpc.types.Controller)."""

    def __init__(
        self, vessel: Vessel, zone: Zone, params: BompcParams | None = None,
        guidance: GuidanceParams | None = None, env: Environment | None = None,
    ) -> None:
        self.vessel = vessel
        self.zone = zone
        self.params = params or BompcParams()
        self.guidance = guidance or GuidanceParams(speed_max_mps=1.3 * vessel.service_speed_mps)
        # The controller's model knows no wind or current: the feedback correction
        # (Eq. 8, 15) absorbs them, as in the paper.
        self._env0 = env or Environment()
        self.env = self._env0
        self._substeps = self._choose_substeps()
        self._steady = SteadySurge.of(vessel)
        self._mem: _Memory | None = None
        self.last_error = ""
        """Why the last held step failed (empty when it did not)."""

    # ---- configuration -------------------------------------------------------------
    def _choose_substeps(self) -> int:
        """Fewest RK4 substeps per T_c that are stable for this vessel."""
        for m in (1, 2, 3, 4, 6, 8, 12, 16):
            try:
                check_step(self.vessel, self.params.t_c_s / m)
            except IntegrationStepError:
                continue
            return m
        raise IntegrationStepError(
            f"no stable RK4 step for vessel {self.vessel.name} at T_c={self.params.t_c_s} s"
        )

    def set_params(self, params: BompcParams) -> None:
        """Take new tunables at the next step (parameter changes from the ground station)."""
        new_period = params.t_c_s != self.params.t_c_s
        self.params = params
        if new_period:
            self._substeps = self._choose_substeps()

    @property
    def failures(self) -> int:
        """Consecutive held steps (failed or non-finite solve); 0 after a good one."""
        return self._mem.failures if self._mem is not None else 0

    def reset(self, own: OwnShip) -> None:
        """Forget prediction errors and start from the actuators as they are now."""
        self._mem = _Memory(n_cmd=own.n_rps, d_cmd=own.delta_rad)
        self.env = self._env0

    # ---- the pipeline ----------------------------------------------------------------
    def step(self, own: OwnShip, target: TargetTrack) -> Setpoint:
        """One BOMPC step: feedback correction, rollout, guidance, QPs, checked command."""
        t0 = time.perf_counter()
        if self._mem is None:
            self.reset(own)
        mem = self._mem
        assert mem is not None
        p = self.params
        lim = _limits(self.vessel, p, own.u_mps if math.isfinite(own.u_mps) else 0.0)
        self._update_prediction_errors(own, mem)
        tgt = predict_target(target, p.n_p, p.t_c_s)
        roll: _Rollout | None = None
        inputs = (own.x_m, own.y_m, own.psi_rad, own.u_mps, own.v_mps, own.r_rad_s, own.n_rps,
                  own.delta_rad, target.x_m, target.y_m, target.course_rad, target.speed_mps,
                  target.speed_rate_mps2, target.turn_rate_rad_s)
        try:
            if not all(math.isfinite(v) for v in inputs):
                raise ArithmeticError("non-finite own-ship or target input")
            n_new, d_new, roll, info = self._optimise(own, tgt, mem, lim)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            n_new, d_new, info = math.nan, math.nan, {"error": 1.0}
            self.last_error = f"{type(exc).__name__}: {exc}"
        ok = math.isfinite(n_new) and math.isfinite(d_new)
        if ok:
            # The QP honours the box; clamp again so no rounding slips past the limits (the
            # actuator's box and rate, not the zero-thrust floor, which only guides the QP).
            n_lo, n_hi = lim.n_rate_box(mem.n_cmd)
            d_lo, d_hi = lim.d_box(mem.d_cmd)
            n_new = min(max(n_new, n_lo), n_hi)
            d_new = min(max(d_new, d_lo), d_hi)
            status = StepStatus.OK
            mem.failures = 0
        else:
            # A failed solve never reaches the actuators: hold the last safe command.
            n_new, d_new, status = mem.n_cmd, mem.d_cmd, StepStatus.HELD
            mem.failures += 1
        if roll is None or status is StepStatus.HELD:
            try:
                roll = self._rollout(own, n_new, d_new, 1)
            except ArithmeticError:
                roll = None
        if roll is not None:
            # The one-step prediction of the command applied, for e_p(k) at the next step.
            mem.pred_u1, mem.pred_psi1 = float(roll.u[1]), float(roll.psi[1])
        else:
            mem.pred_u1 = mem.pred_psi1 = math.nan
        mem.n_cmd, mem.d_cmd = n_new, d_new
        rng = math.hypot(target.x_m - own.x_m, target.y_m - own.y_m)
        return Setpoint(
            n_rps=n_new, delta_rad=d_new, status=status, range_m=rng,
            d_opt_m=info.get("d_opt_m", math.nan),
            desired_heading_rad=info.get("psi_h_rad", math.nan),
            desired_speed_mps=info.get("u_h_mps", math.nan),
            solve_ms=(time.perf_counter() - t0) * 1e3,
            detail={k: v for k, v in info.items()
                    if k not in ("d_opt_m", "psi_h_rad", "u_h_mps")},
        )

    def _update_prediction_errors(self, own: OwnShip, mem: _Memory) -> None:
        """e_pu(k-1), e_pΨ(k-1): measured minus one-step prediction (Eq. 8, 15).

        The surge error also updates the disturbance estimate the rollout carries.
        """
        if not (math.isfinite(mem.pred_u1) and math.isfinite(own.u_mps)
                and math.isfinite(own.psi_rad)):
            return
        p = self.params
        mem.e_pu = own.u_mps - mem.pred_u1
        if p.bias_gain > 0.0:
            b = mem.surge_bias_mps2 + p.bias_gain * mem.e_pu / p.t_c_s
            mem.surge_bias_mps2 = max(-p.bias_max_mps2, min(p.bias_max_mps2, b))
        mem.e_ppsi = wrap_pi(own.psi_rad - mem.pred_psi1)

    # ---- prediction ------------------------------------------------------------------
    def _rollout(self, own: OwnShip, n_cmd: float | NDArray[np.float64],
                 d_cmd: float | NDArray[np.float64], steps: int,
                 step_s: float | None = None) -> _Rollout:
        """Eq. 5-7, 12-14: own ship over ``steps`` of T_c by RK4, actuators following.

        Commands are scalars (held, N_C = 1) or arrays of N_C moves, the last held.
        """
        v = self.vessel
        env = self.env
        step_s = self.params.t_c_s if step_s is None else step_s
        m = max(1, math.ceil(step_s * self._substeps / self.params.t_c_s - 1e-9))
        h = step_s / m
        n_seq = np.atleast_1d(np.asarray(n_cmd, dtype=float))
        d_seq = np.atleast_1d(np.asarray(d_cmd, dtype=float))
        state = np.array([own.u_mps, own.v_mps, own.r_rad_s, own.x_m, own.y_m, own.psi_rad])
        n_act, d_act = own.n_rps, own.delta_rad
        bias = self._mem.surge_bias_mps2 if self._mem is not None else 0.0
        u = np.empty(steps + 1)
        vv = np.empty(steps + 1)
        psi = np.empty(steps + 1)
        x = np.empty(steps + 1)
        y = np.empty(steps + 1)
        u[0], vv[0], psi[0], x[0], y[0] = state[0], state[1], state[5], state[3], state[4]
        for j in range(steps):
            nc = float(n_seq[min(j, n_seq.size - 1)])
            dc = float(d_seq[min(j, d_seq.size - 1)])
            for _ in range(m):
                n_act, d_act = step_actuators(nc, dc, n_act, d_act, h, v)
                state = rk4_step(state, n_act, d_act, h, v, env)
                state[0] += bias * h  # the observed surge disturbance (D12), split off RK4
            u[j + 1], vv[j + 1], psi[j + 1] = state[0], state[1], state[5]
            x[j + 1], y[j + 1] = state[3], state[4]
        if not np.all(np.isfinite(u)) or not np.all(np.isfinite(psi)):
            raise ArithmeticError("non-finite own-ship rollout")
        return _Rollout(u, vv, psi, x, y)

    # ---- objectives --------------------------------------------------------------------
    def _references(self, nominal: _Rollout, tgt: TargetPrediction
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Ψ_h(k+j), u_h(k+j) and d_b(k+j) along the nominal rollout (guidance)."""
        xs, ys, psis = nominal.x[1:], nominal.y[1:], nominal.psi[1:]
        tx, ty, tc, tv = tgt.x_m[1:], tgt.y_m[1:], tgt.course_rad[1:], tgt.speed_mps[1:]
        psi_h = desired_heading(self.guidance, xs, ys, tx, ty, tc)
        u_h, _, d_b = desired_speed(self.guidance, self.zone, xs, ys, psis, tx, ty, tc, tv)
        return psi_h, u_h, d_b

    def _terminal_scale(self) -> float:
        p = self.params
        return math.sqrt(p.q_terminal / p.q1) if p.q1 > 0.0 and p.q_terminal > 0.0 else 0.0

    def _errors(self, roll: _Rollout, psi_h: NDArray[np.float64], u_h: NDArray[np.float64],
                mem: _Memory, n_moves: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Eq. 8-9 and 15-16: corrected predictions minus references, normalised.

        The speed errors end with the terminal row: the steady speed the last move leads
        to, against u_h at the horizon's end, scaled so that Q1·row² = Q_T·error².
        """
        p = self.params
        us = self.vessel.service_speed_mps
        e_u = np.empty(u_h.size + 1)
        e_u[:-1] = (roll.u[1:] + p.h_u * mem.e_pu - u_h) / us  # Eq. 8-9
        # Steady speed with the observed disturbance: u_ss(n) + a_d·τ_u(n).
        n_last = float(n_moves[-1])
        u_ss = self._steady.speed(n_last) + mem.surge_bias_mps2 * self._steady.tau(n_last)
        e_u[-1] = self._terminal_scale() * (u_ss - float(u_h[-1])) / us
        psi_c = roll.psi[1:] + p.h_psi * mem.e_ppsi  # Eq. 15 with e_pΨ(k-1)
        e_psi = wrap_pi_array(psi_c - psi_h)  # Eq. 16, wrapped to (-π, π]
        return e_u, e_psi

    # ---- QP construction and solve -------------------------------------------------------
    def _optimise(self, own: OwnShip, tgt: TargetPrediction, mem: _Memory, lim: Limits
                  ) -> tuple[float, float, _Rollout, dict[str, float]]:
        """SQP inside the propulsion regime, and the regime itself chosen by look-ahead.

        The propeller's feasible set is [n_min, 0] ∪ [n_0, n_max] (D11: no thrust between),
        which no single QP covers. The ship is in one regime, AHEAD or ASTERN (where the
        vessel has astern); each step solves the QP inside the current regime's box, or, when
        crossing the dead zone, ramps towards it at full rate; and a switch of regime is made
        only when its plan beats staying by 10% over a longer look-ahead (D20).
        """
        p = self.params
        nc = p.n_c
        n = np.full(nc, mem.n_cmd)
        d = np.full(nc, mem.d_cmd)
        roll = self._rollout(own, n, d, p.n_p)
        psi_h, u_h, d_b = self._references(roll, tgt)
        info: dict[str, float] = {
            "d_opt_m": float(d_b[0]), "psi_h_rad": float(psi_h[0]), "u_h_mps": float(u_h[0]),
            "e_pu": mem.e_pu, "e_ppsi": mem.e_ppsi, "qp_ms": 0.0, "sqp_iters": 0.0,
            "astern": 0.0,
        }
        refs = (psi_h, u_h)
        e_u, _ = self._errors(roll, psi_h, u_h, mem, n)
        if lim.n_min >= 0.0:
            mem.astern = False
        best, stay_plan = self._in_regime(own, refs, mem, lim, n, d, roll, info)
        mem.steps += 1
        if (lim.n_min < 0.0 and mem.steps % REGIME_CHECK_EVERY == 0
                and mem.steps - mem.switched_at >= p.regime_dwell_steps
                and (mem.astern or float(np.mean(e_u[:-1])) > 0.02
                     or mem.n_cmd < lim.n_floor)):
            if mem.astern:
                level = float(stay_plan[0]) if stay_plan[0] < 0.0 else lim.n_min
                stay_plans = [stay_plan, *self._brakings(mem, lim, u_h, level)]
                switch_plans = [self._ramp_plan(mem, lim, False, u_h)]
            else:
                stay_plans = [stay_plan]
                switch_plans = self._brakings(mem, lim, u_h, lim.n_min)
            stay = min(self._plan_cost(own, refs, mem, lim, plan, best[1])
                       for plan in stay_plans)
            switch, switch_plan = min(
                ((self._plan_cost(own, refs, mem, lim, plan, best[1]), plan)
                 for plan in switch_plans), key=lambda cp: cp[0])
            if switch < p.regime_hysteresis * stay:
                mem.astern = not mem.astern
                mem.switched_at = mem.steps
                first = np.full(nc, switch_plan[0])
                best = (first, best[1], self._rollout(own, first, best[1], p.n_p), best[3])
        info["astern"] = 1.0 if mem.astern else 0.0
        n_best, d_best, roll_best, cost = best
        info["cost"] = cost
        return float(n_best[0]), float(d_best[0]), roll_best, info

    def _in_regime(self, own: OwnShip, refs: tuple[NDArray[np.float64], NDArray[np.float64]],
                   mem: _Memory, lim: Limits, n: NDArray[np.float64], d: NDArray[np.float64],
                   roll: _Rollout, info: dict[str, float]
                   ) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64], _Rollout, float],
                              NDArray[np.float64]]:
        """The step inside the current regime, and the propeller plan it stands for."""
        p = self.params
        nc = p.n_c
        lo, hi = lim.n_rate_box(mem.n_cmd)
        bounds = self._bounds(float(n[0]), float(d[0]), lim, nc)
        if mem.astern:
            if lo > 0.0:  # still crossing the dead zone downwards: keep descending
                plan = self._ramp_plan(mem, lim, True, refs[1])
                return self._ramp_step(own, refs, mem, lim, plan, d, info), plan
            lb_n, ub_n = np.full(nc, lim.n_min), np.zeros(nc)
            lb_n[0], ub_n[0] = lo, min(hi, 0.0)
            bounds = replace(bounds, lb_n=lb_n, ub_n=ub_n)
            if float(n[0]) > ASTERN_SEED_FRACTION * lim.n_min:
                # Astern thrust grows as n², so near n = 0 the rollout barely feels n (the
                # trap of D11 mirrored): linearise from the astern edge of the box instead.
                n = np.full(nc, lo)
        elif hi < lim.n_floor:  # crossing the dead zone upwards: keep climbing
            plan = self._ramp_plan(mem, lim, False, refs[1])
            return self._ramp_step(own, refs, mem, lim, plan, d, info), plan
        best = self._sqp(own, refs, mem, lim, n, d, roll, bounds, info)
        return best, best[0]

    def _brakings(self, mem: _Memory, lim: Limits, u_h: NDArray[np.float64],
                  level: float) -> list[NDArray[np.float64]]:
        """Braking plans (D20): from the last command to ``level`` astern at full rate, held
        there for each of ASTERN_HOLDS_S or for the whole look-ahead, then back up at full
        rate to the trim n. A ship that must shed speed in a turn brakes for seconds, not
        for the whole look-ahead, so each regime is judged by its best plan.
        """
        ramp = self._ramp(lim)
        steps = ramp.size
        down = np.maximum(level, mem.n_cmd - ramp)
        trim = self._trim(lim, u_h)
        plans = [down]
        for hold in ASTERN_HOLDS_S:
            k = max(1, round(hold / self.params.t_c_s))
            if k < steps:
                back = np.minimum(trim, down[k - 1] + ramp[: steps - k])
                plans.append(np.concatenate([down[:k], back]))
        return plans

    def _ramp(self, lim: Limits) -> NDArray[np.float64]:
        """Δn of a full-rate ramp after 1, 2, ... steps of the look-ahead."""
        return np.arange(1, BRANCH_LOOKAHEAD * self.params.n_p + 1) * lim.dn_max

    def _trim(self, lim: Limits, u_h: NDArray[np.float64]) -> float:
        """The ahead rev/s that holds u_h at the horizon's end (at least the floor)."""
        return max(lim.n_floor, min(lim.n_max, self._steady.propeller_for(float(u_h[-1]))))

    def _ramp_plan(self, mem: _Memory, lim: Limits, astern: bool,
                   u_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """Full-rate propeller plan into a regime: down to n_min, or up to the trim n."""
        if astern:
            return np.maximum(lim.n_min, mem.n_cmd - self._ramp(lim))
        return np.minimum(self._trim(lim, u_h), mem.n_cmd + self._ramp(lim))

    def _ramp_step(self, own: OwnShip, refs: tuple[NDArray[np.float64], NDArray[np.float64]],
                   mem: _Memory, lim: Limits, plan: NDArray[np.float64],
                   d: NDArray[np.float64], info: dict[str, float]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], _Rollout, float]:
        """One step along a ramp; the rudder still gets its QP (n held on the ramp)."""
        p = self.params
        nc = p.n_c
        first = np.full(nc, plan[0])
        roll = self._rollout(own, plan[: p.n_p], d, p.n_p)
        b = self._bounds(float(first[0]), float(d[0]), lim, nc)
        b = replace(b, lb_n=first.copy(), ub_n=first.copy())
        _, d_out, roll_out, cost = self._sqp(own, refs, mem, lim, first, d, roll, b, info)
        return first, d_out, roll_out, cost

    def _plan_cost(self, own: OwnShip, refs: tuple[NDArray[np.float64], NDArray[np.float64]],
                   mem: _Memory, lim: Limits, plan: NDArray[np.float64],
                   d: NDArray[np.float64]) -> float:
        """A propeller plan's speed cost over BRANCH_LOOKAHEAD × N_P (u_h held at its end).

        Going astern or not is a slow decision: its effect on a ship's speed plays out over
        tens of seconds, past the QP's horizon. Plans pay for their propeller travel too.
        """
        p = self.params
        k = BRANCH_LOOKAHEAD
        full = np.concatenate([plan, np.full(max(0, k * p.n_p - plan.size), plan[-1])])
        # Coarse steps of k·T_c (the decision is slow; RK4 substeps keep them stable).
        roll = self._rollout(own, full[k - 1::k], d, p.n_p, step_s=k * p.t_c_s)
        u_h_fine = np.concatenate([refs[1], np.full(k * p.n_p - refs[1].size, refs[1][-1])])
        e_u = (roll.u[1:] + p.h_u * mem.e_pu - u_h_fine[k - 1::k]) / self.vessel.service_speed_mps
        travel = float(np.sum(np.abs(np.diff(full, prepend=mem.n_cmd)))) / lim.n_max
        return (p.q1 * float(e_u @ e_u) + p.r1 * (plan[0] / lim.n_max) ** 2
                + p.regime_travel_weight * travel)

    def _sqp(self, own: OwnShip, refs: tuple[NDArray[np.float64], NDArray[np.float64]],
             mem: _Memory, lim: Limits, n: NDArray[np.float64], d: NDArray[np.float64],
             roll: _Rollout, bounds: _Bounds, info: dict[str, float]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], _Rollout, float]:
        """Linearise the rollout, solve, and re-linearise while the true cost improves.

        Each pass shares its rollouts between the two objectives: one sensitivity rollout
        per decision variable and one trial rollout of the command actually to be applied.
        """
        p = self.params
        psi_h, u_h = refs
        n = np.clip(n, bounds.lb_n, bounds.ub_n)
        if not np.array_equal(n, np.full(n.size, mem.n_cmd)):
            roll = self._rollout(own, n, d, p.n_p)
        e_u, e_psi = self._errors(roll, psi_h, u_h, mem, n)
        cost = self._cost(e_u, e_psi, n, d, lim)
        for it in range(p.sqp_iters_max):
            s_un, s_pn = self._sensitivity(own, "n", n, d, roll, lim)
            s_ud, s_pd = self._sensitivity(own, "d", n, d, roll, lim)
            n_new, d_new, lin_cost = self._qp(e_u, e_psi, n, d, s_un, s_pn, s_ud, s_pd,
                                              bounds, lim, info)
            trial = self._rollout(own, n_new, d_new, p.n_p)
            e_u_t, e_psi_t = self._errors(trial, psi_h, u_h, mem, n_new)
            cost_t = self._cost(e_u_t, e_psi_t, n_new, d_new, lim)
            info["sqp_iters"] += 1.0
            if it > 0 and cost_t >= cost:
                break  # re-linearising no longer improves the true cost: keep the last
            n, d, roll, e_u, e_psi, cost = n_new, d_new, trial, e_u_t, e_psi_t, cost_t
            if abs(lin_cost - cost_t) <= p.sqp_tol * max(cost_t, 1e-9):
                break  # the linearisation predicted the true cost: converged
        return n, d, roll, cost

    def _cost(self, e_u: NDArray[np.float64], e_psi: NDArray[np.float64],
              n_moves: NDArray[np.float64], d_moves: NDArray[np.float64], lim: Limits) -> float:
        """Eq. 10 + Eq. 17 (+ the optional move terms): the true cost of a rollout."""
        p = self.params
        mem = self._mem
        assert mem is not None
        dn = np.diff(n_moves, prepend=mem.n_cmd) / lim.n_max
        dd = np.diff(d_moves, prepend=mem.d_cmd) / lim.d_max
        return (p.q1 * float(e_u @ e_u) + p.r1 * float(np.sum((n_moves / lim.n_max) ** 2))
                + p.q2 * float(e_psi @ e_psi)
                + p.r2 * float(np.sum((d_moves / lim.d_max) ** 2))
                + self._r1_move() * float(dn @ dn) + p.r2_move * float(dd @ dd)
                + p.r1_travel * float(np.sum(np.abs(dn))) + p.r2_travel * float(np.sum(np.abs(dd))))

    def _r1_move(self) -> float:
        """r1_move in force: scaled down in ASTERN (ASTERN_MOVE_SCALE)."""
        mem = self._mem
        return self.params.r1_move * (ASTERN_MOVE_SCALE if mem is not None and mem.astern else 1.0)

    def _move_terms(self, nc: int, prev: float, weight: float, scale: float
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """P and c of weight·|Δz/scale|², Δz_0 = z_0 − prev, Δz_i = z_i − z_{i−1}."""
        d = np.eye(nc) - np.eye(nc, k=-1)
        w = weight / scale**2
        e1 = np.zeros(nc)
        e1[0] = prev
        return 2.0 * w * d.T @ d, -2.0 * w * d.T @ e1

    def _bounds(self, n_prev: float, d_prev: float, lim: Limits, nc: int) -> _Bounds:
        """Box for the first move; with N_C > 1, the rate limits between moves as G z ≤ h."""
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
        return _Bounds(lb_n, ub_n, lb_d, ub_d, rate_g,
                       np.full(2 * (nc - 1), lim.dn_max), np.full(2 * (nc - 1), lim.dd_max))

    def _sensitivity(self, own: OwnShip, which: str, n_moves: NDArray[np.float64],
                     d_moves: NDArray[np.float64], base: _Rollout, lim: Limits
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """∂u(k+j)/∂z and ∂Ψ(k+j)/∂z of the rollout by one-sided finite differences."""
        nc = n_moves.size
        steps = base.u.size - 1
        s_u = np.empty((steps + 1, nc))
        s_psi = np.empty((steps, nc))
        top = lim.n_max if which == "n" else lim.d_max
        eps = 1e-3 * top
        for i in range(nc):
            nn, dd = n_moves.copy(), d_moves.copy()
            z = nn if which == "n" else dd
            # Perturb into the regime: astern (z ≤ 0) downwards, ahead upwards unless at n_max.
            step = -eps if z[i] <= 0.0 or z[i] + eps > top else eps
            z[i] += step
            pert = self._rollout(own, nn, dd, steps)
            s_u[:steps, i] = (pert.u[1:] - base.u[1:]) / step
            s_psi[:, i] = (pert.psi[1:] - base.psi[1:]) / step
        # The terminal row depends on the last move of n alone (through u_ss(n)).
        s_u[steps, :] = 0.0
        if which == "n":
            s_u[steps, nc - 1] = self._terminal_scale() * self._steady.slope(float(n_moves[-1]))
        return s_u, s_psi

    def _qp(self, e_u: NDArray[np.float64], e_psi: NDArray[np.float64],
            n: NDArray[np.float64], d: NDArray[np.float64], s_un: NDArray[np.float64],
            s_pn: NDArray[np.float64], s_ud: NDArray[np.float64], s_pd: NDArray[np.float64],
            b: _Bounds, lim: Limits, info: dict[str, float]
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """Build and solve the QP(s) of one pass; return the moves and their linear cost.

        With e(z') = e + S (z' - z), the cost q|e(z')|² + r|z'/scale|² is the QP
        ½ z'ᵀ P z' + cᵀ z' with P = 2(q SᵀS + r/scale² I), c = 2 q Sᵀ(e - S z).
        """
        p = self.params
        us = self.vessel.service_speed_mps
        nc = n.size
        if p.coupling == "joint":
            s = np.block([[s_un / us, s_ud / us], [s_pn, s_pd]])
            e = np.concatenate([e_u, e_psi])
            z = np.concatenate([n, d])
            w_e = np.concatenate([np.full(e_u.size, p.q1), np.full(e_psi.size, p.q2)])
            w_z = np.concatenate([np.full(nc, p.r1 / lim.n_max**2),
                                  np.full(nc, p.r2 / lim.d_max**2)])
            big_p = 2.0 * (s.T @ (w_e[:, None] * s) + np.diag(w_z))
            big_c = 2.0 * s.T @ (w_e * (e - s @ z))
            mp_n, mc_n = self._move_terms(nc, float(self._mem.n_cmd), self._r1_move(), lim.n_max)
            mp_d, mc_d = self._move_terms(nc, float(self._mem.d_cmd), p.r2_move, lim.d_max)
            big_p[:nc, :nc] += mp_n
            big_p[nc:, nc:] += mp_d
            big_c[:nc] += mc_n
            big_c[nc:] += mc_d
            g = h = None
            if b.rate_g is not None:
                zero = np.zeros_like(b.rate_g)
                g = np.block([[b.rate_g, zero], [zero, b.rate_g]])
                h = np.concatenate([b.rate_h_n, b.rate_h_d])
            z_new = self._solve_travel(
                big_p, big_c, np.concatenate([b.lb_n, b.lb_d]), np.concatenate([b.ub_n, b.ub_d]),
                g, h, [(float(self._mem.n_cmd), lim.dn_max, p.r1_travel / lim.n_max),
                       (float(self._mem.d_cmd), lim.dd_max, p.r2_travel / lim.d_max)], info)
            n_new, d_new = z_new[:nc], z_new[nc:]
        else:
            # Eq. 10-11: speed QP over n with δ held (the surge sensitivity to n only).
            s_n = s_un / us
            mp, mc = self._move_terms(nc, float(self._mem.n_cmd), self._r1_move(), lim.n_max)
            big_p = 2.0 * (p.q1 * s_n.T @ s_n + (p.r1 / lim.n_max**2) * np.eye(nc)) + mp
            big_c = 2.0 * p.q1 * s_n.T @ (e_u - s_n @ n) + mc
            n_new = self._solve_travel(
                big_p, big_c, b.lb_n, b.ub_n, b.rate_g, b.rate_h_n,
                [(float(self._mem.n_cmd), lim.dn_max, p.r1_travel / lim.n_max)], info)
            # Eq. 17-18: heading QP over δ with n held (the heading sensitivity to δ only).
            mp, mc = self._move_terms(nc, float(self._mem.d_cmd), p.r2_move, lim.d_max)
            big_p = 2.0 * (p.q2 * s_pd.T @ s_pd + (p.r2 / lim.d_max**2) * np.eye(nc)) + mp
            big_c = 2.0 * p.q2 * s_pd.T @ (e_psi - s_pd @ d) + mc
            d_new = self._solve_travel(
                big_p, big_c, b.lb_d, b.ub_d, b.rate_g, b.rate_h_d,
                [(float(self._mem.d_cmd), lim.dd_max, p.r2_travel / lim.d_max)], info)
        lin_e_u = e_u + s_un @ (n_new - n) / us + s_ud @ (d_new - d) / us
        lin_e_psi = e_psi + s_pn @ (n_new - n) + s_pd @ (d_new - d)
        return n_new, d_new, self._cost(lin_e_u, lin_e_psi, n_new, d_new, lim)

    def _solve_travel(self, big_p: NDArray[np.float64], big_c: NDArray[np.float64],
                      lb: NDArray[np.float64], ub: NDArray[np.float64],
                      g: NDArray[np.float64] | None, h: NDArray[np.float64] | None,
                      blocks: list[tuple[float, float, float]], info: dict[str, float]
                      ) -> NDArray[np.float64]:
        """min ½zᵀPz + cᵀz + Σ_blocks λ Σ|Δz_i| over the box and rates, as a QP (D22).

        z is one block of N_C moves per actuator, each block with (prev, rate, λ). The
        travel term is split into up and down moves, Δz = a − b with a, b ≥ 0, so that
        z = prev + T(a − b) (T: lower-triangular ones) and λ Σ(a + b) is linear. A first
        move's box is a box on (a_0, b_0); later moves' rates are boxes on (a_i, b_i) and
        their ±limits rows G w ≤ h. At the optimum a_i b_i = 0. With every λ = 0 this is
        the plain QP (the rate rows g, h are then used as given).
        """
        if all(lam <= 0.0 for _, _, lam in blocks):
            return self._solve_qp(big_p, big_c, lb, ub, g, h, info)
        nb = len(blocks)
        nc = lb.size // nb
        tri = np.tril(np.ones((nc, nc)))
        m = np.zeros((nb * nc, 2 * nb * nc))
        prev_z = np.empty(nb * nc)
        w_lb = np.zeros(2 * nb * nc)
        w_ub = np.empty(2 * nb * nc)
        lam_w = np.empty(2 * nb * nc)
        for i, (prev, rate, lam) in enumerate(blocks):
            rz, rw = slice(i * nc, (i + 1) * nc), 2 * i * nc
            m[rz, rw:rw + nc], m[rz, rw + nc:rw + 2 * nc] = tri, -tri
            prev_z[rz] = prev
            w_ub[rw:rw + 2 * nc] = rate
            lam_w[rw:rw + 2 * nc] = max(lam, 0.0)
            lo, hi = lb[i * nc], ub[i * nc]
            w_lb[rw], w_ub[rw] = max(0.0, lo - prev), max(0.0, hi - prev)
            w_lb[rw + nc], w_ub[rw + nc] = max(0.0, prev - hi), max(0.0, prev - lo)
        p_w = m.T @ big_p @ m
        p_w += (1e-9 * float(np.max(np.diag(p_w))) + 1e-12) * np.eye(p_w.shape[0])
        c_w = m.T @ (big_p @ prev_z + big_c) + lam_w
        g_w = h_w = None
        if nc > 1:
            later = np.array([i * nc + j for i in range(nb) for j in range(1, nc)])
            g_w = np.vstack([m[later], -m[later]])
            h_w = np.concatenate([ub[later] - prev_z[later], prev_z[later] - lb[later]])
        w = self._solve_qp(p_w, c_w, w_lb, w_ub, g_w, h_w, info)
        return prev_z + m @ w

    def _solve_qp(self, big_p: NDArray[np.float64], big_c: NDArray[np.float64],
                  lb: NDArray[np.float64], ub: NDArray[np.float64],
                  g: NDArray[np.float64] | None, h: NDArray[np.float64] | None,
                  info: dict[str, float]) -> NDArray[np.float64]:
        """min ½zᵀPz + cᵀz s.t. lb ≤ z ≤ ub (and G z ≤ h) through qpsolvers."""
        t0 = time.perf_counter()
        sol = solve_box_qp(big_p, big_c, lb, ub, g, h, self.params.solver)
        info["qp_ms"] += (time.perf_counter() - t0) * 1e3
        return sol


@dataclass(frozen=True, slots=True)
class _Bounds:
    lb_n: NDArray[np.float64]
    ub_n: NDArray[np.float64]
    lb_d: NDArray[np.float64]
    ub_d: NDArray[np.float64]
    rate_g: NDArray[np.float64] | None
    rate_h_n: NDArray[np.float64]
    rate_h_d: NDArray[np.float64]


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
