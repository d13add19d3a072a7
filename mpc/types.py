"""Plain data passed into and out of a controller: own ship, target track, setpoint.

A controller's input is plain data and its output is a setpoint (docs/architecture.md).
Units are SI; the earth frame is NED on a local tangent plane (x north, y east, heading
clockwise from north); the body frame is x forward, y starboard.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Protocol

TRACKERS = ("singer", "imm")
"""The target trackers (config ``[target] tracker``; mpc.tracker.TargetFeed): one Kalman
filter on the Singer manoeuvring-target model (the default), or the multiple-model tracker."""


@dataclass(frozen=True, slots=True)
class OwnShip:
    """Own-ship state at time ``t_s`` in the local NED frame."""

    t_s: float
    x_m: float
    y_m: float
    psi_rad: float
    u_mps: float
    v_mps: float
    r_rad_s: float
    n_rps: float
    """Propeller speed now (measured, or the last command where not measured)."""
    delta_rad: float
    """Rudder angle now (measured, or the last command where not measured)."""


@dataclass(frozen=True, slots=True)
class TargetTrack:
    """Filtered target state at time ``t_s``: position, course, speed and their rates."""

    t_s: float
    x_m: float
    y_m: float
    course_rad: float
    speed_mps: float
    speed_rate_mps2: float = 0.0
    turn_rate_rad_s: float = 0.0
    covariance: Any = None
    """4×4 covariance of [x, y, v_n, v_e] (NED m, m/s), or None where it is not known."""
    forecast: TargetForecast | None = None
    """The tracker's forecast over the horizon with its covariance, or None."""
    coasting: bool = False
    """True while no fix has come for longer than the source's reports allow (dead reckoning)."""


@dataclass(frozen=True, slots=True, eq=False)
class TargetForecast:
    """The target's forecast position: index 0 is ``t0_s``, index j is t0 + j·dt_s."""

    t0_s: float
    dt_s: float
    x_m: Any
    """(n + 1) NED north positions (m)."""
    y_m: Any
    """(n + 1) NED east positions (m)."""
    pos_cov: Any
    """(n + 1) × 2 × 2 covariance of the positions (m²)."""


class StepStatus(enum.Enum):
    """Outcome of one controller step."""

    OK = "ok"
    HELD = "held"
    """The solve failed or gave a non-finite command: the last safe command is held."""


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A controller's command for the actuators, with what it knew when it chose it."""

    n_rps: float
    delta_rad: float
    status: StepStatus = StepStatus.OK
    range_m: float = float("nan")
    d_opt_m: float = float("nan")
    desired_heading_rad: float = float("nan")
    desired_speed_mps: float = float("nan")
    solve_ms: float = 0.0
    detail: dict[str, float] = field(default_factory=dict)


class Controller(Protocol):
    """What the control loop and the evaluator need of a distance-keeping controller."""

    def step(self, own: OwnShip, target: TargetTrack) -> Setpoint:
        """Choose the next command from the current own-ship state and target track."""
        ...

    def reset(self, own: OwnShip) -> None:
        """Forget history (prediction errors, integrators) and start from ``own``."""
        ...

    @property
    def failures(self) -> int:
        """Consecutive steps held (a failed or non-finite solve) up to now; 0 after a good one.

        Three in a row raise the Controller failsafe (autopilot/failsafes.py)."""
        ...
