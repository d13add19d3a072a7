"""The plant: the MMG truth model of own ship, with its own vessel, wind and current.

`Plant` holds the truth state ``[u, v, r, x, y, ψ]`` of the hull's reference point (the
MMG origin, midship, which is also the origin of the daemon's antenna offsets) in NED
metres on a tangent plane at a geodetic ``origin``, and the actuators' *actual* propeller
speed and rudder angle, which the STM32 board emulator moves (it is the board's
``plant_actuators``). ``step(dt)`` integrates the MMG model with those actual values held
over the step: mpc.integrate.rk4_step's RK4, compiled (mpc.mmg_compiled, the same floats).

Devices sample the plant between steps: `state_at(t)` carries the last step's state to
``t`` along its velocity and yaw rate (|t − t_step| ≤ one step), and `antenna(xy, t)` gives
an antenna's NED position and velocity (lever arm rotated by ψ, plus ω × arm) and its
latitude/longitude (drivers.geodesy: pymap3d's formulas on floats).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.geodesy import TangentPlane
from mpc.environment import CALM, Environment
from mpc.integrate import IntegrationStepError
from mpc.mmg import propeller_thrust_torque
from mpc.mmg_compiled import CompiledMmg
from mpc.vessel import Vessel, VesselFileError, load_vessel
from sitl.scenario import Scenario, ScenarioError, perturb_vessel, resolve_vessel_path
from sitl.target import TargetTrajectory

__all__ = ["DEFAULT_ORIGIN", "AntennaTruth", "Plant", "start_state"]

DEFAULT_ORIGIN = (50.78, -1.30, 0.0)
"""Tangent-plane origin (lat°, lon°, alt m) when the caller gives none: the Solent."""


@dataclass(frozen=True, slots=True)
class AntennaTruth:
    """Where an antenna truly is at ``t_s``: NED, ground velocity, and geodetic position."""

    t_s: float
    x_m: float
    y_m: float
    vel_n_mps: float
    vel_e_mps: float
    lat_deg: float
    lon_deg: float
    alt_m: float


def start_state(scenario: Scenario, vessel: Vessel,
                trajectory: TargetTrajectory) -> tuple[NDArray[np.float64], float]:
    """Own ship's state at t = 0 and its propeller speed, placed as the scenario says.

    On the circle of ``start.range_m`` round the target's initial position, at
    ``angle_off_stern`` (+ to the target's port side); heading and speed default to the
    target's; the propeller to the calm-water steady value for that speed.
    """
    from mpc.steady import steady_propeller_speed

    start = scenario.start
    tgt0 = trajectory.state(0.0)
    bearing = tgt0.course_rad + math.pi + start.angle_off_stern_rad
    x0 = tgt0.x_m + start.range_m * math.cos(bearing)
    y0 = tgt0.y_m + start.range_m * math.sin(bearing)
    psi0 = tgt0.course_rad if start.heading_rad is None else start.heading_rad
    u0 = tgt0.speed_mps if start.speed_mps is None else start.speed_mps
    n0 = steady_propeller_speed(vessel, u0) if start.n_rps is None else start.n_rps
    n0 = min(max(n0, vessel.n_min_rps), vessel.n_max_rps)
    return np.array([u0, 0.0, 0.0, x0, y0, psi0]), float(n0)


def scenario_vessels(scenario: Scenario) -> tuple[Vessel, Vessel]:
    """The controller's vessel and the plant's (perturbed) vessel."""
    out = []
    for key, name in (("controller", scenario.vessel.controller),
                      ("plant", scenario.vessel.plant)):
        try:
            out.append(load_vessel(resolve_vessel_path(scenario.source, name)))
        except VesselFileError as exc:
            raise ScenarioError(f"scenario {scenario.source}: [vessel] {key}: {exc}") from None
    return out[0], perturb_vessel(out[1], scenario.vessel.plant_perturb)


def scenario_environment(scenario: Scenario) -> Environment:
    """The scenario's wind and current."""
    e = scenario.environment
    return Environment(e.wind_speed_mps, e.wind_from_rad, e.current_speed_mps, e.current_to_rad)


def shaft_power_w(vessel: Vessel, env: Environment, state: NDArray[np.float64], n: float,
                  model: CompiledMmg | None = None) -> float:
    """Shaft power 2π n Q (all propellers) if K_Q is known, else thrust × speed through water
    (``model``: the same propeller model compiled, for this vessel)."""
    u, v, r, psi = float(state[0]), float(state[1]), float(state[2]), float(state[5])
    if env.current_speed_mps != 0.0:  # the propeller works on the velocity through the water
        cn, ce = env.current_ne_mps()
        u -= cn * math.cos(psi) + ce * math.sin(psi)
        v -= -cn * math.sin(psi) + ce * math.cos(psi)
    thrust, torque = (propeller_thrust_torque(u, v, r, n, vessel) if model is None
                      else model.thrust_torque(u, v, r, n))
    if torque is not None:
        return 2.0 * math.pi * n * float(torque)
    return float(thrust) * max(u, 0.0)


class Plant:
    """Own ship's truth: MMG state, actual actuators, environment, geodetic origin."""

    def __init__(self, vessel: Vessel, env: Environment = CALM, *,
                 state0: NDArray[np.float64] | tuple[float, ...] = (0.0,) * 6,
                 n_rps: float = 0.0, delta_rad: float = 0.0,
                 origin: tuple[float, float, float] = DEFAULT_ORIGIN, t0_s: float = 0.0) -> None:
        """Start at ``state0`` [u, v, r, x, y, ψ] with the actuators at ``n_rps``/``delta_rad``."""
        state = np.asarray(state0, dtype=float)
        if state.shape != (6,) or not np.all(np.isfinite(state)):
            raise ValueError(f"Plant: state0 must be 6 finite numbers, got {state0!r}")
        self.vessel = vessel
        self.env = env
        self.state = state.copy()
        self.n_rps = float(n_rps)
        """Actual propeller speed (rev/s): the board emulator sets it."""
        self.delta_rad = float(delta_rad)
        """Actual rudder angle (rad, + starboard): the board emulator sets it."""
        self.origin = (float(origin[0]), float(origin[1]), float(origin[2]))
        self._plane = TangentPlane(*self.origin)
        self.t_s = float(t0_s)
        """Simulation time of ``state``."""
        self._mmg: CompiledMmg | None = None

    @classmethod
    def from_scenario(cls, scenario: Scenario, trajectory: TargetTrajectory | None = None, *,
                      origin: tuple[float, float, float] | None = None) -> Plant:
        """The scenario's plant vessel (perturbed), wind, current and start state."""
        _, v_plant = scenario_vessels(scenario)
        traj = trajectory or TargetTrajectory(scenario.target, scenario.duration_s)
        state0, n0 = start_state(scenario, v_plant, traj)
        return cls(v_plant, scenario_environment(scenario), state0=state0, n_rps=n0, delta_rad=0.0,
                   origin=origin or DEFAULT_ORIGIN)

    # ---- dynamics ----------------------------------------------------------------------

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s`` with the actual n and δ held (RK4 on the MMG model)."""
        out = self._model().rk4_step(tuple(self.state.tolist()), self.n_rps, self.delta_rad, dt_s)
        new = np.array(out)
        if not all(map(math.isfinite, out)):
            raise IntegrationStepError(
                f"plant state diverged at t = {self.t_s + dt_s:g} s (vessel "
                f"{self.vessel.name!r}, dt_s = {dt_s:g} s)")
        self.state = new
        self.t_s += dt_s

    def shaft_power_w(self) -> float:
        """Shaft power now (the evaluator's definition, for the energy metric): the module's
        shaft_power_w, with the compiled propeller model (the same floats)."""
        return shaft_power_w(self.vessel, self.env, self.state, self.n_rps, self._model())

    def _model(self) -> CompiledMmg:
        """The compiled model of this vessel in this environment (rebuilt if either changed)."""
        mmg = self._mmg
        if mmg is None or mmg.vessel is not self.vessel or mmg.env is not self.env:
            self._mmg = mmg = CompiledMmg(self.vessel, self.env)
        return mmg

    # ---- sampling ----------------------------------------------------------------------

    def state_at(self, t_s: float) -> tuple[float, float, float, float, float, float]:
        """(u, v, r, x, y, ψ) carried from the last step to ``t_s`` along velocity and r."""
        u, v, r, x, y, psi = self.state.tolist()
        dt = t_s - self.t_s
        if dt != 0.0:
            c, s = math.cos(psi), math.sin(psi)
            x += dt * (u * c - v * s)
            y += dt * (u * s + v * c)
            psi += dt * r
        return u, v, r, x, y, psi

    def antenna_ned(self, xy_m: tuple[float, float],
                    t_s: float | None = None) -> tuple[float, float, float, float]:
        """An antenna's NED position and ground velocity (x, y, v_n, v_e) at ``t_s``."""
        u, v, r, x, y, psi = self.state_at(self.t_s if t_s is None else t_s)
        ax, ay = xy_m
        c, s = math.cos(psi), math.sin(psi)
        # v_antenna = v_ref + ω × a in the body frame (ω = r about the down axis).
        ua, va = u - r * ay, v + r * ax
        return (x + ax * c - ay * s, y + ax * s + ay * c,
                ua * c - va * s, ua * s + va * c)

    def antenna(self, xy_m: tuple[float, float], t_s: float | None = None, *,
                offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> AntennaTruth:
        """An antenna's truth at ``t_s``; ``offset_ned_m`` (e.g. noise) is added before geodesy."""
        t = self.t_s if t_s is None else t_s
        x, y, vn, ve = self.antenna_ned(xy_m, t)
        dn, de, dd = offset_ned_m
        lat, lon, alt = self.to_geodetic(x + dn, y + de, dd)
        return AntennaTruth(t, x, y, vn, ve, lat, lon, alt)

    # ---- geodesy -----------------------------------------------------------------------

    def to_geodetic(self, x_m: float, y_m: float, down_m: float = 0.0) -> tuple[float, ...]:
        """(lat°, lon°, alt m) of a NED point on this plant's tangent plane."""
        return self._plane.to_geodetic(float(x_m), float(y_m), float(down_m))

    def from_geodetic(self, lat_deg: float, lon_deg: float,
                      alt_m: float | None = None) -> tuple[float, float, float]:
        """NED (x, y, down) of a geodetic point on this plant's tangent plane."""
        alt = self.origin[2] if alt_m is None else alt_m
        return self._plane.to_ned(float(lat_deg), float(lon_deg), float(alt))

