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
from sitl.plant import scenario_environment, scenario_vessels, shaft_power_w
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
    """The closed loop itself (see the module docstring)."""
    from mpc.actuators import step_actuators
    from mpc.integrate import rk4_step
    from sitl.plant import start_state

    ss = np.random.SeedSequence(sc.seed)
    rng_gnss, rng_target = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(2))
    dt = sc.dt_s
    n_steps = round(sc.duration_s / dt)
    per_ctrl = round(sc.control_period_s / dt)
    trajectory = TargetTrajectory(sc.target, sc.duration_s + sc.control_period_s)
    # Fixes from before t = 0: the target is already tracked when the controller engages.
    sensor = TargetSensor(sc.target_source, trajectory, rng_target,
                          start_s=-sc.target_source.warmup_s)
    tfilter = TargetFilter(_filter_params(sc))

    # Start: placed relative to the target (angle off its stern, + to its port side).
    state, n_act = start_state(sc, v_plant, trajectory)
    delta_act = 0.0

    cols = {k: np.full(n_steps + 1, np.nan) for k in SERIES_KEYS}
    n_ctrl = n_steps // per_ctrl + 1
    step_ms = np.empty(n_ctrl)
    k_ctrl = 0
    held = 0
    cmd_n, cmd_delta = n_act, delta_act
    sp_psi_h = sp_u_h = math.nan
    est = (math.nan, math.nan, math.nan, math.nan)
    gn = sc.gnss
    gnss_period = 1.0 / gn.rate_hz
    silent = [(f.time_s, f.time_s + f.duration_s) for f in sc.faults if f.kind in _SILENT_KINDS]

    for k in range(n_steps + 1):
        t = k * dt
        u, v, r, x, y, psi = state.tolist()
        # Target fixes due by now go into the filter (radar sees from own ship's position).
        for t_fix in sensor.due(t):
            if any(a <= t_fix < b for a, b in silent):  # a target_silent fault: no fix
                continue
            # Own ship at the fix time (straight-line back-extrapolation; exact at t_fix = t).
            ox = x + (t_fix - t) * (u * math.cos(psi) - v * math.sin(psi))
            oy = y + (t_fix - t) * (u * math.sin(psi) + v * math.cos(psi))
            fix = sensor.observe(t_fix, ox, oy)
            pos_std = None
            if sc.target_source.bearing_sigma_rad > 0.0:
                rng_fix = math.hypot(fix.x_m - ox, fix.y_m - oy)
                pos_std = math.hypot(sc.target_source.range_sigma_m,
                                     rng_fix * sc.target_source.bearing_sigma_rad,
                                     sc.target_source.position_sigma_m)
            tfilter.update(fix.t_s, fix.x_m, fix.y_m, fix.vel_n_mps, fix.vel_e_mps,
                           pos_std_m=pos_std)

        if k % per_ctrl == 0 and k < n_steps:
            track = tfilter.track(t)
            # GNSS-like own-ship data from the latest epoch at or before t.
            t_epoch = math.floor(t / gnss_period + 1e-9) * gnss_period
            j = min(k, round(t_epoch / dt))
            own_t = (cols["u_mps"][j], cols["v_mps"][j], cols["r_rad_s"][j],
                     cols["x_m"][j], cols["y_m"][j], cols["psi_rad"][j]) if j < k else (
                u, v, r, x, y, psi)
            e = rng_gnss.standard_normal(6)
            own = OwnShip(
                t_s=t,
                x_m=own_t[3] + gn.position_sigma_m * e[0],
                y_m=own_t[4] + gn.position_sigma_m * e[1],
                psi_rad=own_t[5] + gn.heading_sigma_rad * e[2],
                u_mps=own_t[0] + gn.velocity_sigma_mps * e[3],
                v_mps=own_t[1] + gn.velocity_sigma_mps * e[4],
                r_rad_s=own_t[2] + gn.yaw_rate_sigma_rad_s * e[5],
                n_rps=n_act, delta_rad=delta_act,
            )
            if k == 0:
                ctrl.reset(own)
            if track is not None:
                t0 = time.perf_counter()
                sp = ctrl.step(own, track)
                step_ms[k_ctrl] = (time.perf_counter() - t0) * 1000.0
                k_ctrl += 1
                if sp.status is StepStatus.HELD or not (math.isfinite(sp.n_rps)
                                                        and math.isfinite(sp.delta_rad)):
                    held += 1
                if math.isfinite(sp.n_rps) and math.isfinite(sp.delta_rad):
                    cmd_n, cmd_delta = sp.n_rps, sp.delta_rad
                sp_psi_h, sp_u_h = sp.desired_heading_rad, sp.desired_speed_mps
                est = (track.x_m, track.y_m, track.course_rad, track.speed_mps)

        _record(cols, k, t, state, n_act, delta_act, cmd_n, cmd_delta, est,
                sp_psi_h, sp_u_h, shaft_power_w(v_plant, env, state, n_act))
        if k == n_steps:
            break
        n_act, delta_act = step_actuators(cmd_n, cmd_delta, n_act, delta_act, dt, v_plant)
        state = np.asarray(rk4_step(state, n_act, delta_act, dt, v_plant, env), dtype=float)

    # The target's truth at every row at once (the same values as one state() per row).
    tgt = trajectory.states(np.arange(n_steps + 1) * dt)
    for key, col in zip(("tgt_x_m", "tgt_y_m", "tgt_course_rad", "tgt_speed_mps"), tgt,
                        strict=False):
        cols[key][:] = col
    add_geometry(cols, sc)
    wall = time.perf_counter() - wall0
    steps = step_ms[:k_ctrl]
    metrics = compute_metrics(cols, sc.zone, step_ms=steps, wall_s=wall, held_steps=held)
    notes = []
    ignored = [f for f in sc.faults if f.kind not in _SILENT_KINDS]
    if ignored:
        notes.append(f"{len(ignored)} fault(s) in the scenario were not injected "
                     "(the evaluator acts only on target_silent)")
    return RunResult(sc, name, sc.seed, cols, metrics, steps, held, notes)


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
