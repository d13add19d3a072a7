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
An option (``tail_steps`` > 0, off by default) lengthens the horizon past N_P with a tail
of longer steps whose moves are blocked, tracking the range itself there (D34).

The concerns live apart: the prediction (mpc.prediction: compiled rollouts, exact
sensitivities), the cost (mpc.bompc_cost), the regime choice's plans (mpc.bompc_regime) and
the QP's limits, boxes and solve (mpc.bompc_qp); this module is the pipeline and its memory,
with one StepContext per step. Beyond the paper, the one-step prediction errors also feed
disturbance observers that ride along in every rollout (surge D12, current and yaw D25). A
failed or non-finite solve never reaches the actuators: the last safe command is held and
flagged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import NDArray

from mpc.bompc_cost import terminal_scale, true_cost
from mpc.bompc_qp import (
    Bounds,
    Limits,
    QpSolve,
    bounds,
    limits,
    move_terms,
    solve_box_qp,
    solve_travel,
)
from mpc.bompc_regime import (
    ASTERN_SEED_FRACTION,
    BRANCH_LOOKAHEAD,
    REGIME_CHECK_EVERY,
    brakings,
    lookahead_steps,
    plan_full,
    r1_move_in_force,
    ramp_plan,
)
from mpc.environment import Environment
from mpc.guidance import (
    GuidanceParams,
    Zone,
    desired_heading,
    desired_speed,
    wrap_pi,
    wrap_pi_array,
)
from mpc.integrate import IntegrationStepError, check_step, max_stable_step
from mpc.prediction import Horizon, Predictor
from mpc.steady import Braking, SteadySurge
from mpc.target_filter import TargetPrediction, predict_target, predict_target_steps
from mpc.types import OwnShip, Setpoint, StepStatus, TargetTrack
from mpc.vessel import Vessel


def chord_courses(pred: TargetPrediction, target: TargetTrack, n_steps: int, dt_s: float
                  ) -> TargetPrediction:
    """``pred`` with the course at step j ≥ 1 that of the chord from the forecast's start to
    its position at j (D35); ``pred`` itself without a forecast at ``dt_s`` that long."""
    fc = target.forecast
    if (fc is None or abs(fc.dt_s - dt_s) > 1e-9 * dt_s or len(fc.x_m) < n_steps + 1
            or abs(fc.t0_s - target.t_s) > 1e-6):
        return pred
    dx = np.asarray(fc.x_m[1:n_steps + 1], dtype=float) - float(fc.x_m[0])
    dy = np.asarray(fc.y_m[1:n_steps + 1], dtype=float) - float(fc.y_m[0])
    if not (np.all(np.isfinite(dx)) and np.all(np.isfinite(dy))):
        return pred
    course = pred.course_rad.copy()
    course[1:] = np.arctan2(dy, dx)
    return TargetPrediction(pred.x_m, pred.y_m, course, pred.speed_mps)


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
    """After a switch, the regime is kept at least this many steps (no chattering, D20, D29)."""
    n_p: int = 10
    n_c: int = 1
    tail_steps: int = 0
    """The long horizon (D34): steps after the N_P steps of T_c, each of
    ``tail_step_hull_times`` (0: no tail, the paper's horizon)."""
    tail_step_hull_times: float = 1.0
    """Length of one tail step in hull times L_pp / U_service (the 5415: 15.3 s, the 2 m
    model 1.82 s), so that the tail spans the same share of the hull's dynamics at any scale."""
    tail_moves: int = 1
    """Moves of n and δ over the tail, blocked: each held over consecutive tail steps."""
    tail_substep_hull_times: float = 0.34
    """Longest RK4 substep in the tail, in hull times (the 5415: 5.2 s)."""
    tail_objective: str = "range"
    """What the tail's rows track (D34): "range", (range − d_b) / τ at each tail step's end
    (the quantity the range law is after, so it need not be re-derived along the rollout);
    or "speed", u_h from the guidance along the nominal rollout, as the head does."""
    tail_weight: float = 1.0
    """Weight of a tail step's row (range or speed) per T_c of its length (1: the same time
    integral as the head's speed rows; with tail_steps 6 the best of D34's campaign)."""
    tail_heading_weight: float = 0.0
    """Weight of a tail step's heading error per T_c of its length (0: the heading objective
    is the head's, and the tail's rudder moves only pay r2 and their moves)."""
    target_hold_hull_times: float = 2.0
    """Along the tail, the target's predicted turn and speed rates stop at this time, in hull
    times (the 5415: 31 s, the tracker's forecast span): course and speed held beyond."""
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
    current_gain: float = 0.0
    """Per-step gain of the current observer (0: none, the default; 0.1 for a steady
    cross-set, with r2_move 2 and r2_travel 0.01: D25, D29): the one-step sway error is
    the current across the ship the model misses; the estimate rides along in the rollout
    (hull forces on the water-relative velocity, positions on the ground velocity)."""
    current_max_mps: float = 4.0
    yaw_bias_gain: float = 0.0
    """Per-step gain of the yaw-disturbance observer (0: none, the default; D25, D29): the
    one-step yaw-rate error over T_c is a yaw acceleration the model misses (a wind moment)."""
    yaw_bias_max_rad_s2: float = 0.005
    rudder_trim_gain: float = 0.0
    """Per-step gain of the standing-rudder estimate δ_trim, the applied rudder low-passed
    (time constant T_c / gain): Eq. 17's r2 weighs δ − δ_trim, so a standing rudder against a
    steady set costs nothing once held, and the heading keeps no offset (0: δ itself, as in
    the paper; D25)."""
    zero_thrust_floor: bool = True
    """Keep n at or above the rev/s where the propeller starts to give thrust (the trap)."""
    water_speed_floor: bool = False
    """Put that floor at the speed through the water (D33): over the ground less the current
    along the ship, the model's and the surge disturbance's steady shift b·τ_u(n) read as
    one. Off: at the speed over the ground, which in a following current asks for thrust
    where the propeller should idle."""
    idle: bool = False
    """Idle the propeller where AHEAD's QP rests on the zero-thrust floor (D38): below that
    floor the model gives no thrust, so n = 0 is the same plan to the model and never more
    thrust to the ship (in a following current the floor from the ground speed still
    pushes through the water). While idle the QP is solved from the floor each step, and
    the propeller climbs again as soon as it asks for more than the floor. Off: AHEAD holds n
    at the floor."""
    course_from_forecast: bool = False
    """The target's course at horizon step j from the tracker's forecast (D35): that of the
    chord from now to the forecast position at j, where the track carries a forecast at T_c;
    positions and speeds stay Eq. 4's. Off: Eq. 4's constant turn rate."""
    n_sensitivity: str = "one_sided"
    """How the QP reads the rollout's sensitivity to n (D29): "one_sided", a finite difference
    taken into the regime (astern downwards, ahead upwards unless at n_max), which at the
    astern box edge reads the actuator's clipped side; or "exact", the complex step's
    derivative. The δ sensitivities are always exact."""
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
        if self.tail_steps < 0 or (self.tail_steps > 0
                                   and not 1 <= self.tail_moves <= self.tail_steps):
            raise ValueError("BOMPC's tail needs 1 ≤ tail_moves ≤ tail_steps, got "
                             f"{self.tail_moves} moves over {self.tail_steps} steps")
        if self.tail_steps > 0 and min(self.tail_step_hull_times,
                                       self.tail_substep_hull_times) <= 0.0:
            raise ValueError("BOMPC's tail steps and substeps must be > 0")
        if not 0.0 < self.regime_hysteresis <= 1.0:
            raise ValueError(f"regime_hysteresis must be in (0, 1], got {self.regime_hysteresis}")
        if self.n_sensitivity not in ("one_sided", "exact"):
            raise ValueError("n_sensitivity must be 'one_sided' or 'exact', "
                             f"got {self.n_sensitivity!r}")
        if self.tail_objective not in ("range", "speed"):
            raise ValueError("tail_objective must be 'range' or 'speed', "
                             f"got {self.tail_objective!r}")
        if self.coupling not in ("decoupled", "joint"):
            raise ValueError(f"coupling must be 'decoupled' or 'joint', got {self.coupling!r}")
        if min(self.q1, self.r1, self.q2, self.r2, self.r1_move, self.r2_move,
               self.r1_travel, self.r2_travel, self.q_terminal, self.regime_travel_weight,
               self.regime_dwell_steps, self.tail_weight, self.tail_heading_weight,
               self.target_hold_hull_times) < 0.0:
            raise ValueError("BOMPC weights must be ≥ 0")


@dataclass(slots=True)
class _Rollout:
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    psi: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    r: NDArray[np.float64]


@dataclass(slots=True)
class _Memory:
    """What BOMPC carries from one step to the next."""

    n_cmd: float
    d_cmd: float
    pred_u1: float = math.nan
    pred_psi1: float = math.nan
    pred_v1: float = math.nan
    pred_r1: float = math.nan
    surge_bias_mps2: float = 0.0
    yaw_bias_rad_s2: float = 0.0
    current_ne_mps: tuple[float, float] = (0.0, 0.0)
    """The estimated current (north, east), set towards (D25)."""
    dv1_dcurrent: float = 0.0
    """∂v(k+1)/∂(current across the ship) of the last one-step prediction."""
    d_trim: float = 0.0
    """The standing rudder (the applied one, low-passed): Eq. 17's r2 acts on δ − d_trim."""
    astern: bool = False
    """The propulsion regime: True once switched to ASTERN (D20)."""
    idle: bool = False
    """In AHEAD, the propeller idling at n = 0 below the zero-thrust floor (D38)."""
    steps: int = 0
    switched_at: int = -1_000_000
    e_pu: float = 0.0
    e_ppsi: float = 0.0
    failures: int = 0
    plan_n: NDArray[np.float64] | None = None
    """The last step's moves of n and δ (the long horizon's warm start, D34), or None."""
    plan_d: NDArray[np.float64] | None = None


@dataclass(slots=True)
class StepContext:
    """What one step's optimisation works with: the ship now, its references along the
    horizon (guidance on the nominal rollout), the memory, the limits in force, and the
    figures the step reports."""

    own: OwnShip
    psi_h: NDArray[np.float64]
    u_h: NDArray[np.float64]
    mem: _Memory
    lim: Limits
    info: dict[str, float]
    range_ref: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None
    """With a range-tracking tail (D34): the target's predicted north, east (m) and d_b (m)
    at the end of each tail step."""
    n_prev: float = math.nan
    """The propeller command the QP's moves are priced from: the last one (the memory's),
    or the zero-thrust floor while idling below it (D38)."""


SUBSTEP_LADDER = (1, 2, 3, 4, 6, 8, 12, 16)
"""RK4 substeps per T_c tried: the fewest stable at service speed (``_choose_substeps``),
and finer ones for a step whose rollout diverges (``_optimise_stable``)."""
IDLE_MARGIN = 0.01
"""AHEAD's QP "rests on the floor" within this fraction of n_max (D38)."""

__all__ = ["Bompc", "BompcParams", "Limits", "StepContext", "solve_box_qp"]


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
        self._substeps = self._base_substeps = self._choose_substeps()
        self._steady = SteadySurge.of(vessel)
        self._braking = Braking.of(vessel).decel
        self._mem: _Memory | None = None
        self._pred: Predictor | None = None
        self._predictor()  # compile (or load) the prediction now, not in the first step
        self._horizons: dict[tuple[object, ...], Horizon] = {}
        self._row_w: tuple[Horizon, tuple[float, float],
                           tuple[NDArray[np.float64], NDArray[np.float64]]] | None = None
        self.last_error = ""
        """Why the last held step failed (empty when it did not)."""

    # ---- configuration -------------------------------------------------------------
    def _choose_substeps(self) -> int:
        """Fewest RK4 substeps per T_c that are stable for this vessel."""
        for m in SUBSTEP_LADDER:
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
            self._substeps = self._base_substeps = self._choose_substeps()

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
        self._update_prediction_errors(own, mem)
        u_floor = (self._water_speed(own, mem) if p.water_speed_floor
                   else own.u_mps if math.isfinite(own.u_mps) else 0.0)
        lim = limits(self.vessel, p, u_floor)
        if p.tail_steps > 0:  # the long horizon (D34)
            tgt = predict_target_steps(target, self._qp_horizon().step_s, p.t_c_s,
                                       p.target_hold_hull_times * self._hull_time_s())
        else:
            tgt = predict_target(target, p.n_p, p.t_c_s)
            if p.course_from_forecast:
                tgt = chord_courses(tgt, target, p.n_p, p.t_c_s)
        roll: _Rollout | None = None
        inputs = (own.x_m, own.y_m, own.psi_rad, own.u_mps, own.v_mps, own.r_rad_s, own.n_rps,
                  own.delta_rad, target.x_m, target.y_m, target.course_rad, target.speed_mps,
                  target.speed_rate_mps2, target.turn_rate_rad_s)
        try:
            if not all(math.isfinite(v) for v in inputs):
                raise ArithmeticError("non-finite own-ship or target input")
            n_new, d_new, roll, info = self._optimise_stable(own, tgt, mem, lim)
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
            mem.plan_n = mem.plan_d = None
        if roll is None or status is StepStatus.HELD:
            try:
                roll = self._rollout(own, n_new, d_new, 1)
            except ArithmeticError:
                roll = None
        if roll is not None:
            # The one-step prediction of the command applied, for e_p(k) at the next step.
            mem.pred_u1, mem.pred_psi1 = float(roll.u[1]), float(roll.psi[1])
            mem.pred_v1, mem.pred_r1 = float(roll.v[1]), float(roll.r[1])
            mem.dv1_dcurrent = self._dv1_dcurrent(own, n_new, d_new) if roll is not None else 0.0
        else:
            mem.pred_u1 = mem.pred_psi1 = mem.pred_v1 = mem.pred_r1 = math.nan
        mem.n_cmd, mem.d_cmd = n_new, d_new
        mem.d_trim += p.rudder_trim_gain * (d_new - mem.d_trim)  # D25
        self._substeps = self._base_substeps  # a finer step was for this step's state only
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
        # Sway and yaw (D25). The one-step sway error is read as the current across the
        # ship the model misses (set and drift: ground- against water-referenced velocity),
        # a Gauss-Newton step through ∂v(k+1)/∂current; the one-step yaw-rate error as a
        # yaw acceleration (a wind moment), as the surge error is (D12).
        if not (math.isfinite(mem.pred_v1) and math.isfinite(mem.pred_r1)
                and math.isfinite(own.v_mps) and math.isfinite(own.r_rad_s)):
            return
        if p.current_gain > 0.0 and mem.dv1_dcurrent > 0.02:
            step = p.current_gain * (own.v_mps - mem.pred_v1) / mem.dv1_dcurrent
            cn = mem.current_ne_mps[0] - step * math.sin(own.psi_rad)
            ce = mem.current_ne_mps[1] + step * math.cos(own.psi_rad)
            speed = math.hypot(cn, ce)
            if speed > p.current_max_mps:
                cn, ce = cn * p.current_max_mps / speed, ce * p.current_max_mps / speed
            mem.current_ne_mps = (cn, ce)
        if p.yaw_bias_gain > 0.0:
            br = mem.yaw_bias_rad_s2 + p.yaw_bias_gain / p.t_c_s * (own.r_rad_s - mem.pred_r1)
            mem.yaw_bias_rad_s2 = max(-p.yaw_bias_max_rad_s2, min(p.yaw_bias_max_rad_s2, br))

    def _dv1_dcurrent(self, own: OwnShip, n: float, d: float) -> float:
        """∂v(k+1)/∂(current across the ship): how much of a missed cross current the next
        sway speed shows (about T_c over the sway time constant)."""
        hz = self._horizon(1, None, 1)
        eps = 0.01
        b0 = self._bias()
        b1 = b0.copy()
        b1[3] -= eps * math.sin(own.psi_rad)
        b1[4] += eps * math.cos(own.psi_rad)
        pred = self._predictor()
        s0 = self._start(own)
        nn, dd = np.array([n]), np.array([d])
        v0 = pred.roll(s0, own.n_rps, own.delta_rad, nn, dd, hz, b0)[1, 1]
        v1 = pred.roll(s0, own.n_rps, own.delta_rad, nn, dd, hz, b1)[1, 1]
        return float((v1 - v0) / eps)

    # ---- prediction ------------------------------------------------------------------
    def _rollout(self, own: OwnShip, n_cmd: float | NDArray[np.float64],
                 d_cmd: float | NDArray[np.float64], steps: int,
                 step_s: float | None = None, hz: Horizon | None = None) -> _Rollout:
        """Eq. 5-7, 12-14: own ship over ``steps`` of T_c by RK4, actuators following (or
        over the horizon ``hz``, ``steps`` then unused).

        Commands are scalars (held, N_C = 1) or arrays of N_C moves, the last held.
        """
        n_seq = np.atleast_1d(np.asarray(n_cmd, dtype=float))
        d_seq = np.atleast_1d(np.asarray(d_cmd, dtype=float))
        if hz is None:
            hz = self._horizon(steps, step_s, max(n_seq.size, d_seq.size))
        if n_seq.size < hz.moves:
            n_seq = np.full(hz.moves, n_seq[-1])
        if d_seq.size < hz.moves:
            d_seq = np.full(hz.moves, d_seq[-1])
        out = self._predictor().roll(self._start(own), own.n_rps, own.delta_rad, n_seq, d_seq,
                                     hz, self._bias())
        if not math.isfinite(float(out[:, 0].sum() + out[:, 2].sum())):
            raise ArithmeticError("non-finite own-ship rollout")
        return _Rollout(out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, 4], out[:, 5])

    def _water_speed(self, own: OwnShip, mem: _Memory) -> float:
        """The surge speed through the water the propeller sees, for the zero-thrust floor
        (D11, D33): over the ground less the current along the ship, the model's
        (environment and observer) and the surge disturbance's steady speed shift
        b·τ_u(n) (D12) read as one. 0 without a finite speed."""
        if not math.isfinite(own.u_mps):
            return 0.0
        u_w = own.u_mps - mem.surge_bias_mps2 * self._steady.tau(mem.n_cmd)
        if math.isfinite(own.psi_rad):
            u_w -= self._current_along(mem, own.psi_rad)
        return u_w if math.isfinite(u_w) else own.u_mps

    def _current_along(self, mem: _Memory, psi_rad: float) -> float:
        """The current along a heading (m/s): the model environment's plus the observer's."""
        cn, ce = mem.current_ne_mps
        env_n, env_e = self.env.current_ne_mps()
        return (cn + env_n) * math.cos(psi_rad) + (ce + env_e) * math.sin(psi_rad)

    def _qp_rollout(self, own: OwnShip, n_moves: NDArray[np.float64],
                    d_moves: NDArray[np.float64]) -> _Rollout:
        """The rollout over the QP's horizon (N_P steps of T_c, or the long one)."""
        return self._rollout(own, n_moves, d_moves, self.params.n_p, hz=self._qp_horizon())

    def _start(self, own: OwnShip) -> NDArray[np.float64]:
        return np.array([own.u_mps, own.v_mps, own.r_rad_s, own.x_m, own.y_m, own.psi_rad])

    def _bias(self) -> NDArray[np.float64]:
        """The observed disturbance accelerations (surge, sway, yaw) the rollout carries."""
        mem = self._mem
        if mem is None:
            return np.zeros(5)
        return np.array([mem.surge_bias_mps2, 0.0, mem.yaw_bias_rad_s2, *mem.current_ne_mps])

    def _predictor(self) -> Predictor:
        """The compiled model of this vessel in the controller's environment (cached)."""
        if self._pred is None or self._pred.env is not self.env:
            self._pred = Predictor(self.vessel, self.env)
        return self._pred

    def _horizon(self, steps: int, step_s: float | None, moves: int) -> Horizon:
        """``steps`` prediction steps of ``step_s`` (T_c by default), RK4-substepped."""
        step_s = self.params.t_c_s if step_s is None else step_s
        key = (steps, step_s, moves, self._substeps, self.params.t_c_s)
        hz = self._horizons.get(key)
        if hz is None:
            m = max(1, math.ceil(step_s * self._substeps / self.params.t_c_s - 1e-9))
            hz = Horizon.uniform(steps, step_s, m, moves)
            self._horizons[key] = hz
        return hz

    # ---- the QP's horizon (D34) --------------------------------------------------------
    def _hull_time_s(self) -> float:
        """The hull's time unit L_pp / U_service (s): what the tail's lengths are given in."""
        return self.vessel.lpp_m / self.vessel.service_speed_mps

    def _moves(self) -> int:
        """Moves of each actuator in the QP: N_C, plus the tail's blocked ones."""
        p = self.params
        return p.n_c + (p.tail_moves if p.tail_steps > 0 else 0)

    def _qp_horizon(self) -> Horizon:
        """N_P steps of T_c with N_C moves; with a tail (D34), then ``tail_steps`` steps of
        ``tail_step_hull_times`` whose ``tail_moves`` moves are blocked."""
        p = self.params
        if p.tail_steps == 0:
            return self._horizon(p.n_p, None, p.n_c)
        key = ("long", p.n_p, p.n_c, p.t_c_s, self._substeps, p.tail_steps,
               p.tail_step_hull_times, p.tail_moves, p.tail_substep_hull_times)
        hz = self._horizons.get(key)
        if hz is None:
            step_s = p.tail_step_hull_times * self._hull_time_s()
            sub_s = min(p.tail_substep_hull_times * self._hull_time_s(),
                        max_stable_step(self.vessel))
            m = max(1, math.ceil(step_s / sub_s - 1e-9))
            hz = Horizon.long(p.n_p, p.t_c_s, self._substeps, p.n_c, p.tail_steps, step_s, m,
                              p.tail_moves)
            self._horizons[key] = hz
        return hz

    def _row_weights(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """√ of each step's weight on its speed (or range) and heading rows: 1 in the head;
        √(tail_weight · step / T_c) and √(tail_heading_weight · step / T_c) in the tail
        (None without a tail: all 1)."""
        p = self.params
        if p.tail_steps == 0:
            return None
        hz = self._qp_horizon()
        key = (p.tail_weight, p.tail_heading_weight)
        if self._row_w is None or self._row_w[0] is not hz or self._row_w[1] != key:
            w_u, w_psi = np.ones(hz.steps), np.ones(hz.steps)
            w_u[p.n_p:] = np.sqrt(p.tail_weight * hz.step_s[p.n_p:] / p.t_c_s)
            w_psi[p.n_p:] = np.sqrt(p.tail_heading_weight * hz.step_s[p.n_p:] / p.t_c_s)
            self._row_w = (hz, key, (w_u, w_psi))
        return self._row_w[2]

    def _terminal_at(self) -> tuple[int, int]:
        """The move and step of the terminal row (D13): the last ones; with a tail, the
        head's (D34: the head's last move keeps its anchor on the steady speed)."""
        p = self.params
        if p.tail_steps > 0:
            return p.n_c - 1, p.n_p - 1
        return -1, -1

    def _move_gaps(self) -> NDArray[np.float64] | None:
        """Time between consecutive moves' starts, in T_c (None without a tail: all 1)."""
        if self.params.tail_steps == 0:
            return None
        return np.diff(self._qp_horizon().move_start_s) / self.params.t_c_s

    def _initial_moves(self, mem: _Memory, nc: int
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The moves the step linearises about first: the last command held; with a tail,
        the tail's moves are the last step's plan shifted by T_c (warm start), or, with no
        plan, n held and δ at the standing rudder (a held rudder would circle the tail)."""
        p = self.params
        n = np.full(nc, mem.n_cmd)
        d = np.full(nc, mem.d_cmd)
        if p.tail_steps == 0:
            return n, d
        if mem.plan_n is not None and mem.plan_d is not None and mem.plan_n.size == nc:
            starts = self._qp_horizon().move_start_s
            idx = np.searchsorted(starts, starts + p.t_c_s, side="right") - 1
            n[p.n_c:] = mem.plan_n[idx[p.n_c:]]
            d[p.n_c:] = mem.plan_d[idx[p.n_c:]]
        else:
            d[p.n_c:] = mem.d_trim
        return n, d

    # ---- objectives --------------------------------------------------------------------
    def _references(self, nominal: _Rollout, tgt: TargetPrediction
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Ψ_h(k+j), u_h(k+j) and d_b(k+j) along the nominal rollout (guidance)."""
        xs, ys, psis = nominal.x[1:], nominal.y[1:], nominal.psi[1:]
        tx, ty, tc, tv = tgt.x_m[1:], tgt.y_m[1:], tgt.course_rad[1:], tgt.speed_mps[1:]
        psi_h = desired_heading(self.guidance, xs, ys, tx, ty, tc)
        u_h, _, d_b = desired_speed(self.guidance, self.zone, xs, ys, psis, tx, ty, tc, tv,
                                    self._braking)
        return psi_h, u_h, d_b

    def _errors(self, ctx: StepContext, roll: _Rollout, n_moves: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Eq. 8-9 and 15-16: corrected predictions minus references, normalised.

        The speed errors end with the terminal row: the steady speed the last move leads
        to, against u_h at the horizon's end, scaled so that Q1·row² = Q_T·error².
        """
        p = self.params
        mem, psi_h, u_h = ctx.mem, ctx.psi_h, ctx.u_h
        us = self.vessel.service_speed_mps
        e_u = np.empty(u_h.size + 1)
        e_u[:-1] = (roll.u[1:] + p.h_u * mem.e_pu - u_h) / us  # Eq. 8-9
        if ctx.range_ref is not None:
            # The tail tracks the range itself (D34): (range − d_b) / τ, a closing speed.
            tx, ty, d_b = ctx.range_ref
            rng = np.hypot(tx - roll.x[p.n_p + 1:], ty - roll.y[p.n_p + 1:])
            e_u[p.n_p:-1] = (rng - d_b) / (self.guidance.range_time_constant_s * us)
        # Steady speed with the observed disturbance: u_ss(n) + a_d·τ_u(n) through the water.
        km, kj = self._terminal_at()
        n_last = float(n_moves[km])
        u_ss = self._steady.speed(n_last) + mem.surge_bias_mps2 * self._steady.tau(n_last)
        # ...through the water: over the ground add the current along the final heading (D25).
        u_ss += self._current_along(mem, float(roll.psi[kj + 1]))
        e_u[-1] = terminal_scale(p) * (u_ss - float(u_h[kj])) / us
        psi_c = roll.psi[1:] + p.h_psi * mem.e_ppsi  # Eq. 15 with e_pΨ(k-1)
        e_psi = wrap_pi_array(psi_c - psi_h)  # Eq. 16, wrapped to (-π, π]
        w = self._row_weights()
        if w is not None:  # the tail's rows weigh by their length (D34)
            e_u[:-1] *= w[0]
            e_psi *= w[1]
        return e_u, e_psi

    # ---- QP construction and solve -------------------------------------------------------
    def _optimise_stable(self, own: OwnShip, tgt: TargetPrediction, mem: _Memory,
                         lim: Limits) -> tuple[float, float, _Rollout, dict[str, float]]:
        """``_optimise`` with RK4 substeps refined where the rollout diverges.

        The substeps are chosen stable at service speed; in a hard turn at low speed with
        the propeller race on full rudder the hull's fastest mode is some twenty times
        faster (the 2 m model: −10.9 against −0.36 s⁻¹, a stable step of 0.26 s against
        1.54 s), and one RK4 step per T_c diverges. Such a step is solved again, from the
        same memory, at the next finer count of the ladder; the count stays refined for
        the rest of the step (its one-step prediction) and is restored after it.
        """
        snapshot = replace(mem)
        while True:
            try:
                out = self._optimise(own, tgt, mem, lim)
            except ArithmeticError as exc:
                finer = [m for m in SUBSTEP_LADDER if m > self._substeps]
                if not finer or "rollout" not in str(exc):
                    raise
                self._substeps = finer[0]
                for f in fields(mem):  # the failed try may have moved the memory on
                    setattr(mem, f.name, getattr(snapshot, f.name))
                continue
            out[3]["substeps"] = float(self._substeps)
            return out

    def _optimise(self, own: OwnShip, tgt: TargetPrediction, mem: _Memory, lim: Limits
                  ) -> tuple[float, float, _Rollout, dict[str, float]]:
        """SQP inside the propulsion regime, and the regime itself chosen by look-ahead.

        The propeller's feasible set is [n_min, 0] ∪ [n_0, n_max] (D11: no thrust between),
        which no single QP covers. The ship is in one regime, AHEAD or ASTERN (where the
        vessel has astern); each step solves the QP inside the current regime's box, or, when
        crossing the dead zone, ramps towards it at full rate; and a switch of regime is made
        only when its plan beats staying by 10% over a longer look-ahead (D20,
        mpc.bompc_regime).
        """
        p = self.params
        nc = self._moves()
        n, d = self._initial_moves(mem, nc)
        roll = self._qp_rollout(own, n, d)
        psi_h, u_h, d_b = self._references(roll, tgt)
        info: dict[str, float] = {
            "d_opt_m": float(d_b[0]), "psi_h_rad": float(psi_h[0]), "u_h_mps": float(u_h[0]),
            "e_pu": mem.e_pu, "e_ppsi": mem.e_ppsi, "qp_ms": 0.0, "sqp_iters": 0.0,
            "astern": 0.0,
        }
        ctx = StepContext(own, psi_h, u_h, mem, lim, info, n_prev=mem.n_cmd)
        if p.tail_steps > 0 and p.tail_objective == "range":
            ctx.range_ref = (tgt.x_m[p.n_p + 1:], tgt.y_m[p.n_p + 1:], d_b[p.n_p:])
        e_u, _ = self._errors(ctx, roll, n)
        if lim.n_min >= 0.0:
            mem.astern = False
        best, stay_plan = self._in_regime(ctx, n, d, roll)
        mem.steps += 1
        if (lim.n_min < 0.0 and mem.steps % REGIME_CHECK_EVERY == 0
                and mem.steps - mem.switched_at >= p.regime_dwell_steps
                and (mem.astern or float(np.mean(e_u[:p.n_p])) > 0.02
                     or mem.n_cmd < lim.n_floor)):
            trim = self._trim(ctx)
            if mem.astern:
                level = float(stay_plan[0]) if stay_plan[0] < 0.0 else lim.n_min
                stay_plans = [stay_plan,
                              *brakings(mem.n_cmd, lim, trim, level, p.n_p, p.t_c_s)]
                switch_plans = [ramp_plan(mem.n_cmd, lim, False, trim, p.n_p)]
            else:
                stay_plans = [stay_plan]
                switch_plans = brakings(mem.n_cmd, lim, trim, lim.n_min, p.n_p, p.t_c_s)
            stay = min(self._plan_cost(ctx, plan, best[1]) for plan in stay_plans)
            switch, switch_plan = min(
                ((self._plan_cost(ctx, plan, best[1]), plan) for plan in switch_plans),
                key=lambda cp: cp[0])
            if switch < p.regime_hysteresis * stay:
                mem.astern = not mem.astern
                mem.switched_at = mem.steps
                first = np.full(nc, switch_plan[0])
                best = (first, best[1], self._qp_rollout(own, first, best[1]), best[3])
        if mem.astern or lim.n_floor <= 0.0:
            mem.idle = False  # astern, or a ship with no way on: nothing to idle below
        info["astern"] = 1.0 if mem.astern else 0.0
        info["idle"] = 1.0 if mem.idle else 0.0
        n_best, d_best, roll_best, cost = best
        info["cost"] = cost
        if p.tail_steps > 0:
            mem.plan_n, mem.plan_d = n_best.copy(), d_best.copy()
        return float(n_best[0]), float(d_best[0]), roll_best, info

    def _in_regime(self, ctx: StepContext, n: NDArray[np.float64], d: NDArray[np.float64],
                   roll: _Rollout
                   ) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64], _Rollout, float],
                              NDArray[np.float64]]:
        """The step inside the current regime, and the propeller plan it stands for."""
        p = self.params
        nc = self._moves()
        mem, lim = ctx.mem, ctx.lim
        lo, hi = lim.n_rate_box(mem.n_cmd)
        box = bounds(float(n[0]), float(d[0]), lim, nc, self._move_gaps())
        if mem.astern:
            if lo > 0.0:  # still crossing the dead zone downwards: keep descending
                plan = ramp_plan(mem.n_cmd, lim, True, self._trim(ctx), p.n_p)
                return self._ramp_step(ctx, plan, d), plan
            lb_n, ub_n = np.full(nc, lim.n_min), np.zeros(nc)
            lb_n[0], ub_n[0] = lo, min(hi, 0.0)
            box = replace(box, lb_n=lb_n, ub_n=ub_n)
            if float(n[0]) > ASTERN_SEED_FRACTION * lim.n_min:
                # Astern thrust grows as n², so near n = 0 the rollout barely feels n (the
                # trap of D11 mirrored): linearise from the astern edge of the box instead.
                n = np.full(nc, lo)
        elif p.idle and mem.idle and lim.n_floor > 0.0:
            return self._idle_step(ctx, d)
        elif hi < lim.n_floor:  # crossing the dead zone upwards: keep climbing
            plan = ramp_plan(mem.n_cmd, lim, False, self._trim(ctx), p.n_p)
            return self._ramp_step(ctx, plan, d), plan
        elif p.tail_steps > 0:
            # AHEAD: the later moves stay where the propeller gives thrust (the trap of D11).
            lb_n = box.lb_n.copy()
            lb_n[1:] = np.maximum(lb_n[1:], min(lim.n_floor, lim.n_max))
            box = replace(box, lb_n=lb_n)
        best = self._sqp(ctx, n, d, roll, box)
        if (p.idle and not mem.astern and lim.n_floor > 0.0
                and box.lb_n[0] >= lim.n_floor and mem.n_cmd >= lim.n_floor
                and float(best[0][0]) <= lim.n_floor + IDLE_MARGIN * lim.n_max):
            mem.idle = True  # the QP rests on the floor: idle below it instead (D38)
            return self._idle_command(ctx, best)
        return best, self._plan_of_moves(best[0])

    def _idle_step(self, ctx: StepContext, d: NDArray[np.float64]
                   ) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64], _Rollout, float],
                              NDArray[np.float64]]:
        """A step while idle (D38): the AHEAD QP solved from the floor, as if n stood there
        (to the model the same thrust, none), then either idle on or climb."""
        lim = ctx.lim
        nc = self._moves()
        floor = lim.n_floor
        n_cmd = ctx.mem.n_cmd
        # The moves are priced from the floor, not from the idling n.
        at_floor = replace(ctx, n_prev=max(n_cmd, floor))
        start = np.full(nc, at_floor.n_prev)
        box = bounds(at_floor.n_prev, float(d[0]), lim, nc, self._move_gaps())
        if self.params.tail_steps > 0:  # as in AHEAD: the later moves give thrust
            box = replace(box, lb_n=np.maximum(box.lb_n, min(floor, lim.n_max)))
        best = self._sqp(at_floor, start, d, self._qp_rollout(ctx.own, start, d), box)
        if float(best[0][0]) <= floor + IDLE_MARGIN * lim.n_max:
            return self._idle_command(ctx, best)
        ctx.mem.idle = False  # the plan wants thrust: climb at full rate (the dead zone's ramp)
        first = np.full(nc, min(float(best[0][0]), lim.n_rate_box(n_cmd)[1]))
        roll = self._qp_rollout(ctx.own, first, best[1])
        return (first, best[1], roll, best[3]), self._plan_of_moves(best[0])

    def _idle_command(self, ctx: StepContext,
                      best: tuple[NDArray[np.float64], NDArray[np.float64], _Rollout, float]
                      ) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64], _Rollout,
                                       float], NDArray[np.float64]]:
        """n down towards 0 at full rate, the QP's rudder kept (D38)."""
        nc = self._moves()
        n_idle = max(0.0, ctx.lim.n_rate_box(ctx.mem.n_cmd)[0])
        first = np.full(nc, n_idle)
        roll = self._qp_rollout(ctx.own, first, best[1])
        return (first, best[1], roll, best[3]), self._plan_of_moves(first)

    def _plan_of_moves(self, moves: NDArray[np.float64]) -> NDArray[np.float64]:
        """The QP's n moves as a propeller plan per T_c over the regime look-ahead (D20);
        without a tail the moves are that already (move i holds from step i)."""
        p = self.params
        if p.tail_steps == 0:
            return moves
        t = p.t_c_s * np.arange(lookahead_steps(p.n_p))
        starts = self._qp_horizon().move_start_s
        return moves[np.searchsorted(starts, t + 1e-9 * p.t_c_s, side="right") - 1]

    def _trim(self, ctx: StepContext) -> float:
        """The ahead rev/s that holds u_h at the horizon's end (at least the floor)."""
        lim = ctx.lim
        u_end = float(ctx.u_h[self.params.n_p - 1])  # the head's end (D34: not the tail's)
        return max(lim.n_floor, min(lim.n_max, self._steady.propeller_for(u_end)))

    def _ramp_step(self, ctx: StepContext, plan: NDArray[np.float64], d: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], _Rollout, float]:
        """One step along a ramp; the rudder still gets its QP (n held on the ramp)."""
        p = self.params
        nc = self._moves()
        first = np.full(nc, plan[0])
        if p.tail_steps > 0:
            roll = self._qp_rollout(ctx.own, first, d)
        else:
            roll = self._rollout(ctx.own, plan[: p.n_p], d, p.n_p)
        b = bounds(float(first[0]), float(d[0]), ctx.lim, nc, self._move_gaps())
        b = replace(b, lb_n=first.copy(), ub_n=first.copy())
        _, d_out, roll_out, cost = self._sqp(ctx, first, d, roll, b)
        return first, d_out, roll_out, cost

    def _plan_errors(self, ctx: StepContext, plan: NDArray[np.float64], d: NDArray[np.float64]
                     ) -> NDArray[np.float64]:
        """A plan's normalised speed errors over the look-ahead (u_h held at its end)."""
        p = self.params
        k = BRANCH_LOOKAHEAD
        full = plan_full(plan, p.n_p)
        if p.tail_steps > 0:
            # The long horizon (D34): the rudder as the QP plans it, u_h from its references.
            hz = self._qp_horizon()
            t0 = k * p.t_c_s * np.arange(p.n_p)
            d_coarse = d[np.searchsorted(hz.move_start_s, t0, side="right") - 1]
            roll = self._rollout(ctx.own, full[k - 1::k], d_coarse, p.n_p, step_s=k * p.t_c_s)
            u_ref = np.interp(t0 + k * p.t_c_s, hz.end_s, ctx.u_h)
            return (roll.u[1:] + p.h_u * ctx.mem.e_pu - u_ref) / self.vessel.service_speed_mps
        # Coarse steps of k·T_c (the decision is slow; RK4 substeps keep them stable).
        roll = self._rollout(ctx.own, full[k - 1::k], d, p.n_p, step_s=k * p.t_c_s)
        u_h = ctx.u_h
        u_h_fine = np.concatenate([u_h, np.full(k * p.n_p - u_h.size, u_h[-1])])
        return ((roll.u[1:] + p.h_u * ctx.mem.e_pu - u_h_fine[k - 1::k])
                / self.vessel.service_speed_mps)

    def _plan_cost(self, ctx: StepContext, plan: NDArray[np.float64], d: NDArray[np.float64]
                   ) -> float:
        """A propeller plan's speed cost over BRANCH_LOOKAHEAD × N_P (u_h held at its end).

        Going astern or not is a slow decision: its effect on a ship's speed plays out over
        tens of seconds, past the QP's horizon. Plans pay for their propeller travel too.
        """
        p = self.params
        full = plan_full(plan, p.n_p)
        e_u = self._plan_errors(ctx, plan, d)
        travel = float(np.sum(np.abs(np.diff(full, prepend=ctx.mem.n_cmd)))) / ctx.lim.n_max
        return (p.q1 * float(e_u @ e_u) + p.r1 * (plan[0] / ctx.lim.n_max) ** 2
                + p.regime_travel_weight * travel)

    def _sqp(self, ctx: StepContext, n: NDArray[np.float64], d: NDArray[np.float64],
             roll: _Rollout, box: Bounds
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], _Rollout, float]:
        """Linearise the rollout, solve, and re-linearise while the true cost improves.

        Each pass takes the exact sensitivities of the rollout to every move (one compiled
        call) and one trial rollout of the command actually to be applied.
        """
        p = self.params
        own = ctx.own
        n = np.clip(n, box.lb_n, box.ub_n)
        # (With a tail the rollout is taken again: its moves may differ from the one given.)
        if p.tail_steps > 0 or not np.array_equal(n, np.full(n.size, ctx.n_prev)):
            roll = self._qp_rollout(own, n, d)
        e_u, e_psi = self._errors(ctx, roll, n)
        cost = self._cost(ctx, e_u, e_psi, n, d)
        for it in range(p.sqp_iters_max):
            _, s_un, s_pn, s_ud, s_pd = self._sensitivities(own, n, d, ctx.u_h.size, ctx.lim,
                                                            ctx.range_ref)
            n_new, d_new, lin_cost = self._qp(ctx, e_u, e_psi, n, d, s_un, s_pn, s_ud, s_pd,
                                              box)
            trial = self._qp_rollout(own, n_new, d_new)
            e_u_t, e_psi_t = self._errors(ctx, trial, n_new)
            cost_t = self._cost(ctx, e_u_t, e_psi_t, n_new, d_new)
            ctx.info["sqp_iters"] += 1.0
            if it > 0 and cost_t >= cost:
                break  # re-linearising no longer improves the true cost: keep the last
            n, d, roll, e_u, e_psi, cost = n_new, d_new, trial, e_u_t, e_psi_t, cost_t
            if abs(lin_cost - cost_t) <= p.sqp_tol * max(cost_t, 1e-9):
                break  # the linearisation predicted the true cost: converged
        return n, d, roll, cost

    def _cost(self, ctx: StepContext, e_u: NDArray[np.float64], e_psi: NDArray[np.float64],
              n_moves: NDArray[np.float64], d_moves: NDArray[np.float64]) -> float:
        """The true cost of a rollout (mpc.bompc_cost.true_cost)."""
        mem = ctx.mem
        return true_cost(self.params, ctx.lim, e_u, e_psi, n_moves, d_moves, ctx.n_prev,
                         mem.d_cmd, mem.d_trim, self._r1_move(mem))

    def _r1_move(self, mem: _Memory) -> float:
        """r1_move in force (scaled down in ASTERN)."""
        return r1_move_in_force(self.params.r1_move, mem.astern)

    def _sensitivities(self, own: OwnShip, n_moves: NDArray[np.float64],
                       d_moves: NDArray[np.float64], steps: int, lim: Limits,
                       range_ref: tuple[NDArray[np.float64], NDArray[np.float64],
                                        NDArray[np.float64]] | None = None
                       ) -> tuple[_Rollout, NDArray[np.float64], NDArray[np.float64],
                                  NDArray[np.float64], NDArray[np.float64]]:
        """The rollout and ∂u(k+j)/∂z, ∂Ψ(k+j)/∂z for z = n moves, δ moves: exact
        (complex-step, mpc.prediction), all from one compiled call.

        The surge rows end with the terminal row, which depends on the last move of n alone
        (through u_ss(n)); with a tail (D34) on the head's last move, and with ``range_ref``
        the tail's rows are ∂(range / (τ·U))/∂z, from the positions' sensitivities.
        """
        nc = n_moves.size
        hz = self._qp_horizon()
        if steps != hz.steps:
            raise ValueError(f"sensitivities over {steps} steps asked of a {hz.steps}-step QP "
                             "horizon")
        one_sided = self.params.n_sensitivity == "one_sided"
        out, sens = self._predictor().roll_sens(self._start(own), own.n_rps, own.delta_rad,
                                                n_moves, d_moves, hz, self._bias(),
                                                n_sens=not one_sided)
        if not np.all(np.isfinite(out)) or not np.all(np.isfinite(sens)):
            raise ArithmeticError("non-finite own-ship rollout or sensitivity")
        roll = _Rollout(out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, 4], out[:, 5])
        s_un = np.zeros((steps + 1, nc))
        s_ud = np.zeros((steps + 1, nc))
        s_un[:steps] = sens[:nc, 1:, 0].T
        s_ud[:steps] = sens[nc:, 1:, 0].T
        km, _ = self._terminal_at()
        s_un[steps, km] = terminal_scale(self.params) * self._steady.slope(float(n_moves[km]))
        s_pn = sens[:nc, 1:, 2].T.copy()
        s_pd = sens[nc:, 1:, 2].T.copy()
        s_xn = s_yn = None
        if range_ref is not None:
            s_xn = sens[:nc, 1:, 3].T.copy()
            s_yn = sens[:nc, 1:, 4].T.copy()
        if one_sided:
            self._one_sided_n(own, n_moves, d_moves, roll, s_un, s_pn, lim.n_max, s_xn, s_yn)
        if range_ref is not None and s_xn is not None and s_yn is not None:
            # ∂range/∂z = −(LOS unit)·∂p/∂z, over τ·U as the rows (D34).
            tx, ty, _ = range_ref
            k = self.params.n_p
            dx, dy = tx - roll.x[k + 1:], ty - roll.y[k + 1:]
            rng = np.maximum(np.hypot(dx, dy), 1e-6)
            scale = 1.0 / (self.guidance.range_time_constant_s * self.vessel.service_speed_mps)
            us = self.vessel.service_speed_mps
            ex, ey = (-dx / rng * scale * us)[:, None], (-dy / rng * scale * us)[:, None]
            s_un[k:steps] = ex * s_xn[k:] + ey * s_yn[k:]
            s_ud[k:steps] = (ex * sens[nc:, k + 1:, 3].T + ey * sens[nc:, k + 1:, 4].T)
        w = self._row_weights()
        if w is not None:  # as the errors' rows (D34)
            s_un[:steps] *= w[0][:, None]
            s_ud[:steps] *= w[0][:, None]
            s_pn *= w[1][:, None]
            s_pd *= w[1][:, None]
        return roll, s_un, s_pn, s_ud, s_pd

    def _one_sided_n(self, own: OwnShip, n_moves: NDArray[np.float64],
                     d_moves: NDArray[np.float64], base: _Rollout, s_un: NDArray[np.float64],
                     s_pn: NDArray[np.float64], top: float,
                     s_xn: NDArray[np.float64] | None = None,
                     s_yn: NDArray[np.float64] | None = None) -> None:
        """∂u/∂n and ∂Ψ/∂n (and ∂x/∂n, ∂y/∂n where asked) by one-sided differences into
        the regime (D29), in place."""
        steps = base.u.size - 1
        eps = 1e-3 * top
        for i in range(n_moves.size):
            nn = n_moves.copy()
            # Into the regime: astern (n ≤ 0) downwards, ahead upwards unless at n_max.
            step = -eps if nn[i] <= 0.0 or nn[i] + eps > top else eps
            nn[i] += step
            pert = self._qp_rollout(own, nn, d_moves)
            s_un[:steps, i] = (pert.u[1:] - base.u[1:]) / step
            s_pn[:, i] = (pert.psi[1:] - base.psi[1:]) / step
            if s_xn is not None and s_yn is not None:
                s_xn[:, i] = (pert.x[1:] - base.x[1:]) / step
                s_yn[:, i] = (pert.y[1:] - base.y[1:]) / step

    def _qp(self, ctx: StepContext, e_u: NDArray[np.float64], e_psi: NDArray[np.float64],
            n: NDArray[np.float64], d: NDArray[np.float64], s_un: NDArray[np.float64],
            s_pn: NDArray[np.float64], s_ud: NDArray[np.float64], s_pd: NDArray[np.float64],
            b: Bounds) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """Build and solve the QP(s) of one pass; return the moves and their linear cost.

        With e(z') = e + S (z' - z), the cost q|e(z')|² + r|z'/scale|² is the QP
        ½ z'ᵀ P z' + cᵀ z' with P = 2(q SᵀS + r/scale² I), c = 2 q Sᵀ(e - S z).
        """
        p = self.params
        lim, mem = ctx.lim, ctx.mem
        solve = self._qp_solve(ctx.info)
        us = self.vessel.service_speed_mps
        nc = n.size
        gaps = self._move_gaps()
        rate_n: float | NDArray[np.float64] = lim.dn_max
        rate_d: float | NDArray[np.float64] = lim.dd_max
        if gaps is not None:  # a move's largest change: the rate over the time since the last
            rate_n = lim.dn_max * np.concatenate([[1.0], gaps])
            rate_d = lim.dd_max * np.concatenate([[1.0], gaps])
        if p.coupling == "joint":
            s = np.block([[s_un / us, s_ud / us], [s_pn, s_pd]])
            e = np.concatenate([e_u, e_psi])
            z = np.concatenate([n, d])
            w_e = np.concatenate([np.full(e_u.size, p.q1), np.full(e_psi.size, p.q2)])
            w_z = np.concatenate([np.full(nc, p.r1 / lim.n_max**2),
                                  np.full(nc, p.r2 / lim.d_max**2)])
            big_p = 2.0 * (s.T @ (w_e[:, None] * s) + np.diag(w_z))
            big_c = 2.0 * s.T @ (w_e * (e - s @ z))
            big_c[nc:] -= 2.0 * (p.r2 / lim.d_max**2) * mem.d_trim
            mp_n, mc_n = move_terms(nc, ctx.n_prev, self._r1_move(mem), lim.n_max)
            mp_d, mc_d = move_terms(nc, float(mem.d_cmd), p.r2_move, lim.d_max)
            big_p[:nc, :nc] += mp_n
            big_p[nc:, nc:] += mp_d
            big_c[:nc] += mc_n
            big_c[nc:] += mc_d
            g = h = None
            if b.rate_g is not None:
                zero = np.zeros_like(b.rate_g)
                g = np.block([[b.rate_g, zero], [zero, b.rate_g]])
                h = np.concatenate([b.rate_h_n, b.rate_h_d])
            z_new = solve_travel(
                big_p, big_c, np.concatenate([b.lb_n, b.lb_d]), np.concatenate([b.ub_n, b.ub_d]),
                g, h, [(ctx.n_prev, rate_n, p.r1_travel / lim.n_max),
                       (float(mem.d_cmd), rate_d, p.r2_travel / lim.d_max)], solve)
            n_new, d_new = z_new[:nc], z_new[nc:]
        else:
            # Eq. 10-11: speed QP over n with δ held (the surge sensitivity to n only).
            s_n = s_un / us
            mp, mc = move_terms(nc, ctx.n_prev, self._r1_move(mem), lim.n_max)
            big_p = 2.0 * (p.q1 * s_n.T @ s_n + (p.r1 / lim.n_max**2) * np.eye(nc)) + mp
            big_c = 2.0 * p.q1 * s_n.T @ (e_u - s_n @ n) + mc
            n_new = solve_travel(
                big_p, big_c, b.lb_n, b.ub_n, b.rate_g, b.rate_h_n,
                [(ctx.n_prev, rate_n, p.r1_travel / lim.n_max)], solve)
            # Eq. 17-18: heading QP over δ with n held (the heading sensitivity to δ only).
            mp, mc = move_terms(nc, float(mem.d_cmd), p.r2_move, lim.d_max)
            big_p = 2.0 * (p.q2 * s_pd.T @ s_pd + (p.r2 / lim.d_max**2) * np.eye(nc)) + mp
            big_c = (2.0 * p.q2 * s_pd.T @ (e_psi - s_pd @ d) + mc
                     - 2.0 * (p.r2 / lim.d_max**2) * mem.d_trim)
            d_new = solve_travel(
                big_p, big_c, b.lb_d, b.ub_d, b.rate_g, b.rate_h_d,
                [(float(mem.d_cmd), rate_d, p.r2_travel / lim.d_max)], solve)
        lin_e_u = e_u + s_un @ (n_new - n) / us + s_ud @ (d_new - d) / us
        lin_e_psi = e_psi + s_pn @ (n_new - n) + s_pd @ (d_new - d)
        return n_new, d_new, self._cost(ctx, lin_e_u, lin_e_psi, n_new, d_new)

    def _qp_solve(self, info: dict[str, float]) -> QpSolve:
        """min ½zᵀPz + cᵀz s.t. lb ≤ z ≤ ub (and G z ≤ h) by the configured backend, timed."""
        solver = self.params.solver

        def solve(big_p: NDArray[np.float64], big_c: NDArray[np.float64],
                  lb: NDArray[np.float64], ub: NDArray[np.float64],
                  g: NDArray[np.float64] | None, h: NDArray[np.float64] | None
                  ) -> NDArray[np.float64]:
            t0 = time.perf_counter()
            sol = solve_box_qp(big_p, big_c, lb, ub, g, h, solver)
            info["qp_ms"] += (time.perf_counter() - t0) * 1e3
            return sol
        return solve
