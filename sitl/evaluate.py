"""Closed-loop evaluator: controller + plant + target, no daemon (``sitl run``).

The plant is `sitl.plant.Plant`: the MMG truth model with its own vessel parameters (the
scenario may perturb the controller's copy), wind and current, its actuators moved by
mpc.actuators.step_actuators. It steps at the scenario's dt_s; the controller runs every
control_period_s on noisy own-ship data (GNSS-like) and on the target's track. The target
path is the daemon's: `sitl.devices.target.TargetSim` encodes each report as the real source
does (AIS, TTM + TLL, MAVLink), the driver's decoder reads it back, and `mpc.tracker.
TargetFeed` makes one measurement per fix for the scenario's tracker, with the source noise
`autopilot sim` writes into the daemon's config. The scenario's target faults are applied;
a fault the evaluator cannot simulate refuses the file (`simulated_faults`). All randomness
comes from one SeedSequence, spawned as sitl.world.World spawns it, so a seed gives the same
run and the same target noise as ``autopilot sim``. Wall-clock time is measured
(perf_counter) and never used for control.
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
from mpc.tracker import SourceNoise, TargetFeed, track_timeout_s
from mpc.types import Controller, OwnShip, StepStatus, TargetTrack
from sitl.devices.target import TargetSim
from sitl.metrics import compute_metrics
from sitl.plant import Plant, scenario_environment, scenario_vessels, start_state
from sitl.scenario import (
    GNSS_LATENCY_S,
    FaultSpec,
    Scenario,
    ScenarioError,
    load_scenario,
    with_overrides,
)
from sitl.target import TargetTrajectory

TRAJECTORY_MARGIN_S = 60.0
"""The target's track is built this far past the run (as sitl.world's)."""

SERIES_KEYS = (
    "t_s", "x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_rad_s",
    "n_rps", "delta_rad", "n_cmd_rps", "delta_cmd_rad",
    "tgt_x_m", "tgt_y_m", "tgt_course_rad", "tgt_speed_mps",
    "est_x_m", "est_y_m", "est_course_rad", "est_speed_mps",
    "range_m", "d_opt_m", "beta_rad", "in_zone",
    "psi_h_rad", "u_h_mps", "shaft_power_w",
)
"""Columns of a run's time series, one row per plant step (controller values held)."""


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


def run_scenario(
    scenario: Scenario | str, controller: str = "bompc", *, seed: int | None = None,
    duration_s: float | None = None, controller_obj: Controller | None = None,
    **overrides: Any,
) -> RunResult:
    """Run one controller on one scenario in closed loop and compute the metrics."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    sc = with_overrides(sc, seed=seed, duration_s=duration_s)
    wall0 = time.perf_counter()
    simulated_faults(sc)  # refuse a fault the evaluator cannot act on, before any work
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
    reports reach the tracker, the controller steps at its period, the row is recorded and the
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
        loop.advance(k)
    return loop.result(sc, name, wall0)


def simulated_faults(sc: Scenario) -> tuple[FaultSpec, ...]:
    """The scenario's faults, if `sitl run` can act on them all; else ScenarioError.

    The evaluator simulates the target's reports, so it acts on ``target_silent`` (and its
    alias ``target_outage``) and ``target_jump``; GNSS, board, ground-station and controller
    faults need the daemon (``autopilot sim``).
    """
    for i, fault in enumerate(sc.faults):
        if fault.kind not in TARGET_FAULTS:
            raise ScenarioError(
                f"scenario {sc.source}: [[faults]][{i}] kind {fault.kind!r} is not simulated "
                f"by `sitl run` (only {', '.join(TARGET_FAULTS)}); run it with `autopilot sim`")
    return tuple(sorted(sc.faults, key=lambda f: f.time_s))


TARGET_FAULTS = ("target_silent", "target_outage", "target_jump")
"""Fault kinds `sitl run` acts on: the ones on the target's reports."""


class _TargetLink:
    """The target's reports as the daemon gets them: TargetSim's bytes, the driver's decoder,
    then `mpc.tracker.TargetFeed` with the scenario's source noise (the daemon's config
    written by `autopilot sim` carries the same numbers)."""

    def __init__(self, sc: Scenario, trajectory: TargetTrajectory, plant: Plant,
                 rng: np.random.Generator) -> None:
        from drivers.targets import TargetDecoder

        spec = sc.target_source
        self.plant = plant
        self.sim = TargetSim(spec, trajectory, plant, rng)
        self.feed = TargetFeed(spec.kind, scenario_source_noise(spec),
                               period_s=self.sim.period_s, tracker=spec.tracker,
                               weave=spec.weave)
        self.timeout_s = (track_timeout_s(self.feed.period_s) if spec.target_timeout_s is None
                          else track_timeout_s(self.feed.period_s, spec.target_timeout_s))
        self.faults = list(simulated_faults(sc))
        self._decode: Any
        if spec.kind == "mavlink":
            self._decode = _mavlink_decoder()
        else:
            dec = TargetDecoder(spec.kind)
            self._decode = dec.feed
        self._k = 0

    def advance(self, t: float) -> None:
        """Send and take every report due by ``t`` (at the times TargetSim serves them)."""
        sensor = self.sim.sensor
        while sensor.report_time(self._k) <= t + 1e-9:
            t_r = sensor.report_time(self._k)
            self._k += 1
            while self.faults and self.faults[0].time_s <= t_r + 1e-9:
                fault = self.faults.pop(0)
                if fault.kind == "target_jump":
                    p = dict(fault.params)
                    self.sim.jump(float(p.get("dx_m", 20.0)), float(p.get("dy_m", 0.0)))
                else:
                    self.sim.silent(fault.duration_s, at_s=fault.time_s)
            if self.sim.silent_at(t_r):
                continue
            data = self.sim.report(t_r)
            # As in the daemon: a radar's range and bearing are placed off own ship, whose
            # first navigation fix comes GNSS_LATENCY_S after t = 0 (before it, unusable).
            own = self.plant.state_at(t_r)
            own_xy = (own[3], own[4]) if t_r >= GNSS_LATENCY_S else None
            for obs in self._decode(data, t_r):
                self.feed.update(obs, own_xy, self._to_ned)

    def _to_ned(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        x, y, _ = self.plant.from_geodetic(lat_deg, lon_deg)
        return x, y

    def track(self, t: float) -> TargetTrack | None:
        """The track at t, None before it exists or once older than the Target timeout."""
        tr = self.feed.track(t)
        if tr is None or self.expired(t):
            return None
        return tr

    def expired(self, t: float) -> bool:
        """True once the last fix taken is older than the Target timeout (the failsafe's
        test in the daemon: a tracker that has a fix but no track yet is not lost)."""
        return t - self.feed.tracker.last_update_s > self.timeout_s


def _mavlink_decoder() -> Any:
    """Bytes → target observations, as the daemon's dedicated MAVLink target link does."""
    from pymavlink.dialects.v20 import common as mavlink2

    from drivers.mavlink_target import MavlinkTargetDecoder

    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    dec = MavlinkTargetDecoder()
    wanted = {mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink2.MAVLINK_MSG_ID_FOLLOW_TARGET}

    def decode(data: bytes, t: float) -> list[Any]:
        out: list[Any] = []
        for msg in mav.parse_buffer(data) or []:
            if msg.get_msgId() in wanted:
                out += dec.decode(msg, t)
        return out

    return decode


def scenario_source_noise(spec: Any) -> SourceNoise:
    """The tracker's noise for a scenario's target source (0 = the source's default)."""
    return SourceNoise.for_source(spec.kind, position_std_m=spec.position_sigma_m,
                                  range_std_m=spec.range_sigma_m,
                                  bearing_std_rad=spec.bearing_sigma_rad,
                                  velocity_std_mps=spec.velocity_sigma_mps)


class _Loop:
    """State of one closed-loop run: plant, target link, controller, own-ship noise, series.

    The controller engages at the first control step with a target track, as the operator
    of ``autopilot sim`` selects FOLLOW once the target is tracked; until then, and while the
    track is lost (older than the Target failsafe's timeout: the daemon's HOLD), the
    propeller holds the start speed and the rudder is centred, or both stop once lost.
    """

    def __init__(self, sc: Scenario, ctrl: Controller, v_plant: Any, env: Any) -> None:
        self.sc = sc
        self.ctrl = ctrl
        # The same streams as sitl.world.World: bow GNSS, stern GNSS, board, target.
        rng_gnss, _, _, rng_target = (np.random.Generator(np.random.PCG64(s))
                                      for s in np.random.SeedSequence(sc.seed).spawn(4))
        self.rng_gnss = rng_gnss
        self.dt = sc.dt_s
        self.n_steps = round(sc.duration_s / self.dt)
        self.per_ctrl = round(sc.control_period_s / self.dt)
        self.gnss_period = 1.0 / sc.gnss.rate_hz
        self.trajectory = TargetTrajectory(sc.target, sc.duration_s + TRAJECTORY_MARGIN_S)
        # Start: placed relative to the target (angle off its stern, + to its port side).
        state0, n0 = start_state(sc, v_plant, self.trajectory)
        self.plant = Plant(v_plant, env, state0=state0, n_rps=n0, delta_rad=0.0)
        self.target = _TargetLink(sc, self.trajectory, self.plant, rng_target)
        self.cols = {k: np.full(self.n_steps + 1, np.nan) for k in SERIES_KEYS}
        self.step_ms = np.empty(self.n_steps // self.per_ctrl + 1)
        self.k_ctrl = 0
        self.held = 0
        self.cmd = (n0, 0.0)
        self.engaged = False
        self.lost = False
        self.sp = (math.nan, math.nan)
        self.est = (math.nan, math.nan, math.nan, math.nan)
        self.notes: list[str] = []

    def feed_target(self, t: float) -> None:
        """The target's reports due by now go into the tracker."""
        self.target.advance(t)

    def own_ship(self, k: int, t: float) -> OwnShip:
        """GNSS-like own-ship data from the latest epoch at or before t, with its noise."""
        gn = self.sc.gnss
        t_epoch = math.floor(t / self.gnss_period + 1e-9) * self.gnss_period
        j = min(k, round(t_epoch / self.dt))
        c = self.cols
        u, v, r, x, y, psi = ((c["u_mps"][j], c["v_mps"][j], c["r_rad_s"][j], c["x_m"][j],
                               c["y_m"][j], c["psi_rad"][j]) if j < k
                              else tuple(self.plant.state.tolist()))
        e = self.rng_gnss.standard_normal(6)
        return OwnShip(
            t_s=t, x_m=x + gn.position_sigma_m * e[0], y_m=y + gn.position_sigma_m * e[1],
            psi_rad=psi + gn.heading_sigma_rad * e[2], u_mps=u + gn.velocity_sigma_mps * e[3],
            v_mps=v + gn.velocity_sigma_mps * e[4], r_rad_s=r + gn.yaw_rate_sigma_rad_s * e[5],
            n_rps=self.plant.n_rps, delta_rad=self.plant.delta_rad)

    def control(self, k: int, t: float) -> None:
        """One controller step on the track, or HOLD once the track is lost."""
        own = self.own_ship(k, t)
        track = self.target.track(t)
        if track is None:
            if self.engaged and not self.lost and self.target.expired(t):
                self.lost = True
                self.notes.append(f"target track lost at {t:g} s: HOLD (the Target failsafe)")
            if self.engaged:
                # Lost: HOLD. Not lost, but no track this step (a restarted filter without
                # a velocity yet): FOLLOW commands a stop, as the daemon's FollowMode does.
                self.cmd = (0.0, 0.0)
            return
        if self.lost:
            return  # HOLD until the operator resumes (FS_RESUME 0: the daemon's default)
        if not self.engaged:
            self.ctrl.reset(own)
            self.engaged = True
        t0 = time.perf_counter()
        sp = self.ctrl.step(own, track)
        self.step_ms[self.k_ctrl] = (time.perf_counter() - t0) * 1000.0
        self.k_ctrl += 1
        finite = math.isfinite(sp.n_rps) and math.isfinite(sp.delta_rad)
        if sp.status is StepStatus.HELD or not finite:
            self.held += 1
        if finite:
            self.cmd = (sp.n_rps, sp.delta_rad)
        self.sp = (sp.desired_heading_rad, sp.desired_speed_mps)
        self.est = (track.x_m, track.y_m, track.course_rad, track.speed_mps)

    def record(self, k: int, t: float) -> None:
        """This plant step's row."""
        p = self.plant
        _record(self.cols, k, t, p.state, p.n_rps, p.delta_rad, self.cmd[0], self.cmd[1],
                self.est, self.sp[0], self.sp[1], p.shaft_power_w())

    def advance(self, k: int) -> None:
        """Actuators towards the command at their rates, then the plant over one dt (as
        World's loop)."""
        from mpc.actuators import step_actuators

        p = self.plant
        p.n_rps, p.delta_rad = (float(v) for v in step_actuators(
            self.cmd[0], self.cmd[1], p.n_rps, p.delta_rad, self.dt, p.vessel))
        p.step(self.dt)
        p.t_s = (k + 1) * self.dt

    def result(self, sc: Scenario, name: str, wall0: float) -> RunResult:
        """The target's truth for every row, the geometry, and the metrics."""
        cols = self.cols
        tgt = self.trajectory.states(np.arange(self.n_steps + 1) * self.dt)
        for key, col in zip(("tgt_x_m", "tgt_y_m", "tgt_course_rad", "tgt_speed_mps"), tgt,
                            strict=False):
            cols[key][:] = col
        add_geometry(cols, sc)
        wall = time.perf_counter() - wall0
        steps = self.step_ms[:self.k_ctrl]
        metrics = compute_metrics(cols, sc.zone, step_ms=steps, wall_s=wall,
                                  held_steps=self.held)
        return RunResult(sc, name, sc.seed, cols, metrics, steps, self.held, self.notes)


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
