"""Closed-loop evaluator: controller + plant + target, no daemon (``sitl run``).

The plant is the MMG truth model with its own vessel parameters (the scenario may perturb
the controller's copy), wind and current, and the actuators' rate limits and lag
(mpc.actuators.step_actuators). It steps at the scenario's dt_s; the controller runs every
control_period_s on noisy own-ship data (GNSS-like) and on the TargetFilter's track of
noisy target fixes. All randomness comes from one seeded numpy Generator, so a seed gives
the same run. Wall-clock time is measured (perf_counter) and never used for control.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpc.controllers import build_controller
from mpc.guidance import in_zone, optimal_distance, stern_angle
from mpc.target_filter import TargetFilter, TargetFilterParams
from mpc.types import Controller, OwnShip, StepStatus
from sitl.metrics import compute_metrics
from sitl.plant import scenario_environment, scenario_vessels
from sitl.scenario import (
    Scenario,
    load_scenario,
    with_overrides,
)
from sitl.target import TargetSensor, TargetTrajectory

SERIES_KEYS = (
    "t_s", "x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_rad_s",
    "n_rps", "delta_rad", "n_cmd_rps", "delta_cmd_rad",
    "tgt_x_m", "tgt_y_m", "tgt_course_rad", "tgt_speed_mps",
    "est_x_m", "est_y_m", "est_course_rad", "est_speed_mps",
    "range_m", "d_opt_m", "beta_rad", "in_zone",
    "psi_h_rad", "u_h_mps", "shaft_power_w",
)
"""Columns of a run's time series, one row per plant step (controller values held)."""

_SILENT_KINDS = ("target_silent", "target_outage")
"""Fault kinds the evaluator acts on: the target sensor gives no fix while one lasts."""


@dataclass
class RunResult:
    """A closed-loop run: its inputs, the plant-rate time series and the metrics."""

    scenario: Scenario
    controller: str
    seed: int
    series: dict[str, NDArray[np.float64]]
    metrics: dict[str, Any]
    step_ms: NDArray[np.float64]
    held_steps: int = 0
    notes: list[str] = field(default_factory=list)


def _filter_params(scenario: Scenario) -> TargetFilterParams:
    """The target filter's noise model, matched to the scenario's source."""
    s = scenario.target_source
    pos = math.hypot(s.position_sigma_m, s.range_sigma_m)
    return TargetFilterParams(pos_std_m=max(pos, 0.01), vel_std_mps=max(s.velocity_sigma_mps,
                                                                        0.01))


def run_scenario(
    scenario: Scenario | str, controller: str = "bompc", *, seed: int | None = None,
    duration_s: float | None = None, controller_obj: Controller | None = None,
    **overrides: Any,
) -> RunResult:
    """Run one controller on one scenario in closed loop and compute the metrics."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    sc = with_overrides(sc, seed=seed, duration_s=duration_s)
    wall0 = time.perf_counter()
    v_ctrl, v_plant = scenario_vessels(sc)
    env = scenario_environment(sc)
    if controller_obj is None:
        kwargs = {**sc.overrides_for(controller), **overrides}
        if controller == "pid":
            kwargs.setdefault("dt_s", sc.control_period_s)
        ctrl = build_controller(controller, v_ctrl, sc.zone, sc.guidance, **kwargs)
    else:
        ctrl = controller_obj
    return _simulate(sc, controller, ctrl, v_ctrl, v_plant, env, wall0)


def _simulate(sc: Scenario, name: str, ctrl: Controller, v_ctrl: Any, v_plant: Any, env: Any,
              wall0: float) -> RunResult:
    """The closed loop itself (see the module docstring): at each plant step the target's due
    fixes reach the filter, the controller steps at its period, the row is recorded and the
    plant (actuators, then the MMG model) advances."""
    loop = _Loop(sc, ctrl, v_plant, env)
    for k in range(loop.n_steps + 1):
        t = k * loop.dt
        loop.feed_target(t)
        if k % loop.per_ctrl == 0 and k < loop.n_steps:
            loop.control(k, t)
        loop.record(k, t)
        if k == loop.n_steps:
            break
        loop.advance()
    return loop.result(sc, name, wall0)


class _Loop:
    """The evaluator's closed loop: the plant, the target sensor and filter, the controller's
    latest command, and the recorded columns."""

    def __init__(self, sc: Scenario, ctrl: Controller, v_plant: Any, env: Any) -> None:
        from sitl.plant import Plant, start_state

        ss = np.random.SeedSequence(sc.seed)
        self.rng_gnss, rng_target = (np.random.Generator(np.random.PCG64(s))
                                     for s in ss.spawn(2))
        self.sc, self.ctrl = sc, ctrl
        self.dt = sc.dt_s
        self.n_steps = round(sc.duration_s / self.dt)
        self.per_ctrl = round(sc.control_period_s / self.dt)
        self.trajectory = TargetTrajectory(sc.target, sc.duration_s + sc.control_period_s)
        # Fixes from before t = 0: the target is already tracked when the controller engages.
        self.sensor = TargetSensor(sc.target_source, self.trajectory, rng_target,
                                   start_s=-sc.target_source.warmup_s)
        self.tfilter = TargetFilter(_filter_params(sc))
        # Start: placed relative to the target (angle off its stern, + to its port side).
        state, n0 = start_state(sc, v_plant, self.trajectory)
        self.plant = Plant(v_plant, env, state0=state, n_rps=n0, delta_rad=0.0)
        self.cols = {k: np.full(self.n_steps + 1, np.nan) for k in SERIES_KEYS}
        self.step_ms = np.empty(self.n_steps // self.per_ctrl + 1)
        self.k_ctrl = 0
        self.held = 0
        self.cmd_n, self.cmd_delta = n0, 0.0
        self.sp_psi_h = self.sp_u_h = math.nan
        self.est = (math.nan, math.nan, math.nan, math.nan)
        self.gnss_period = 1.0 / sc.gnss.rate_hz
        self.silent = [(f.time_s, f.time_s + f.duration_s) for f in sc.faults
                       if f.kind in _SILENT_KINDS]

    def feed_target(self, t: float) -> None:
        """Target fixes due by now go into the filter (radar sees from own ship's position)."""
        u, v, _, x, y, psi = self.plant.state.tolist()
        src = self.sc.target_source
        for t_fix in self.sensor.due(t):
            if any(a <= t_fix < b for a, b in self.silent):  # a target_silent fault: no fix
                continue
            # Own ship at the fix time (straight-line back-extrapolation; exact at t_fix = t).
            ox = x + (t_fix - t) * (u * math.cos(psi) - v * math.sin(psi))
            oy = y + (t_fix - t) * (u * math.sin(psi) + v * math.cos(psi))
            fix = self.sensor.observe(t_fix, ox, oy)
            pos_std = None
            if src.bearing_sigma_rad > 0.0:
                rng_fix = math.hypot(fix.x_m - ox, fix.y_m - oy)
                pos_std = math.hypot(src.range_sigma_m, rng_fix * src.bearing_sigma_rad,
                                     src.position_sigma_m)
            self.tfilter.update(fix.t_s, fix.x_m, fix.y_m, fix.vel_n_mps, fix.vel_e_mps,
                                pos_std_m=pos_std)

    def own_ship(self, k: int, t: float) -> OwnShip:
        """GNSS-like own-ship data from the latest epoch at or before t, with its noise."""
        gn, cols = self.sc.gnss, self.cols
        t_epoch = math.floor(t / self.gnss_period + 1e-9) * self.gnss_period
        j = min(k, round(t_epoch / self.dt))
        own_t = (cols["u_mps"][j], cols["v_mps"][j], cols["r_rad_s"][j],
                 cols["x_m"][j], cols["y_m"][j], cols["psi_rad"][j]) if j < k else tuple(
            self.plant.state.tolist())
        e = self.rng_gnss.standard_normal(6)
        return OwnShip(
            t_s=t,
            x_m=own_t[3] + gn.position_sigma_m * e[0],
            y_m=own_t[4] + gn.position_sigma_m * e[1],
            psi_rad=own_t[5] + gn.heading_sigma_rad * e[2],
            u_mps=own_t[0] + gn.velocity_sigma_mps * e[3],
            v_mps=own_t[1] + gn.velocity_sigma_mps * e[4],
            r_rad_s=own_t[2] + gn.yaw_rate_sigma_rad_s * e[5],
            n_rps=self.plant.n_rps, delta_rad=self.plant.delta_rad,
        )

    def control(self, k: int, t: float) -> None:
        """One controller step on the filter's track; a non-finite command is not applied."""
        track = self.tfilter.track(t)
        own = self.own_ship(k, t)
        if k == 0:
            self.ctrl.reset(own)
        if track is None:
            return
        t0 = time.perf_counter()
        sp = self.ctrl.step(own, track)
        self.step_ms[self.k_ctrl] = (time.perf_counter() - t0) * 1000.0
        self.k_ctrl += 1
        finite = math.isfinite(sp.n_rps) and math.isfinite(sp.delta_rad)
        if sp.status is StepStatus.HELD or not finite:
            self.held += 1
        if finite:
            self.cmd_n, self.cmd_delta = sp.n_rps, sp.delta_rad
        self.sp_psi_h, self.sp_u_h = sp.desired_heading_rad, sp.desired_speed_mps
        self.est = (track.x_m, track.y_m, track.course_rad, track.speed_mps)

    def record(self, k: int, t: float) -> None:
        """This plant step's row."""
        p = self.plant
        _record(self.cols, k, t, p.state, p.n_rps, p.delta_rad, self.cmd_n, self.cmd_delta,
                self.est, self.sp_psi_h, self.sp_u_h, p.shaft_power_w())

    def advance(self) -> None:
        """The actuators move towards the command at their rates; the plant steps."""
        from mpc.actuators import step_actuators

        p = self.plant
        p.n_rps, p.delta_rad = step_actuators(self.cmd_n, self.cmd_delta, p.n_rps, p.delta_rad,
                                              self.dt, p.vessel)
        p.step(self.dt)

    def result(self, sc: Scenario, name: str, wall0: float) -> RunResult:
        """The target's truth for every row, the geometry, and the metrics."""
        cols, dt = self.cols, self.dt
        tgt = self.trajectory.states(np.arange(self.n_steps + 1) * dt)
        for key, col in zip(("tgt_x_m", "tgt_y_m", "tgt_course_rad", "tgt_speed_mps"), tgt,
                            strict=False):
            cols[key][:] = col
        add_geometry(cols, sc)
        wall = time.perf_counter() - wall0
        steps = self.step_ms[:self.k_ctrl]
        metrics = compute_metrics(cols, sc.zone, step_ms=steps, wall_s=wall,
                                  held_steps=self.held)
        notes = []
        ignored = [f for f in sc.faults if f.kind not in _SILENT_KINDS]
        if ignored:
            notes.append(f"{len(ignored)} fault(s) in the scenario were not injected "
                         "(the evaluator acts only on target_silent)")
        return RunResult(sc, name, sc.seed, cols, metrics, steps, self.held, notes)


def _record(cols: dict[str, NDArray[np.float64]], k: int, t: float, state: NDArray[np.float64],
            n: float, delta: float, cmd_n: float, cmd_delta: float,
            est: tuple[float, float, float, float], psi_h: float, u_h: float,
            power: float) -> None:
    """Write one plant-rate row (the target's truth is filled for all rows at the end)."""
    cols["t_s"][k] = t
    for key, value in zip(("u_mps", "v_mps", "r_rad_s", "x_m", "y_m", "psi_rad"), state,
                          strict=True):
        cols[key][k] = value
    cols["n_rps"][k], cols["delta_rad"][k] = n, delta
    cols["n_cmd_rps"][k], cols["delta_cmd_rad"][k] = cmd_n, cmd_delta
    (cols["est_x_m"][k], cols["est_y_m"][k], cols["est_course_rad"][k],
     cols["est_speed_mps"][k]) = est
    cols["psi_h_rad"][k], cols["u_h_mps"][k] = psi_h, u_h
    cols["shaft_power_w"][k] = power


def add_geometry(cols: dict[str, NDArray[np.float64]], sc: Scenario) -> None:
    """Truth range, stern angle, d_opt and in-zone flag, vectorised over the run."""
    dx = cols["tgt_x_m"] - cols["x_m"]
    dy = cols["tgt_y_m"] - cols["y_m"]
    cols["range_m"][:] = np.hypot(dx, dy)
    beta = stern_angle(cols["x_m"], cols["y_m"], cols["tgt_x_m"], cols["tgt_y_m"],
                       cols["tgt_course_rad"])
    cols["beta_rad"][:] = beta
    cols["d_opt_m"][:] = optimal_distance(sc.zone, beta)
    cols["in_zone"][:] = in_zone(sc.zone, cols["x_m"], cols["y_m"], cols["tgt_x_m"],
                                 cols["tgt_y_m"], cols["tgt_course_rad"]).astype(float)


def run_many(
    scenario: Scenario | str, controllers: Sequence[str], *, seed: int | None = None,
    duration_s: float | None = None,
) -> dict[str, RunResult]:
    """The same scenario (same seed, so the same noise) with each controller in turn."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    return {name: run_scenario(sc, name, seed=seed, duration_s=duration_s)
            for name in controllers}
