"""Modes: one class each, with enter/exit/update and capability flags.

Numbers follow ArduPilot Rover's for the same meaning (0 MANUAL, 4 HOLD, 6 FOLLOW), so
every existing ground station shows the right name. The base class's ``can_enter`` does the
shared checks (needs a position? needs a target?) from the capability flags; the vehicle
calls it before it switches, then ``exit`` on the old mode and ``enter`` on the new one.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import ClassVar

from mpc.types import OwnShip, Setpoint, TargetTrack


class ModeNumber(enum.IntEnum):
    """Custom-mode numbers, as ArduPilot Rover's."""

    MANUAL = 0
    HOLD = 4
    FOLLOW = 6


@dataclass(frozen=True, slots=True)
class ModeInputs:
    """What a mode may look at in one control step."""

    now_s: float
    own: OwnShip | None
    target: TargetTrack | None
    manual_n_frac: float | None
    """Manual throttle in [-1, 1] (None if no fresh MANUAL_CONTROL)."""
    manual_rudder_frac: float | None
    """Manual rudder in [-1, 1], positive to starboard (None if no fresh input)."""


@dataclass(frozen=True, slots=True)
class Command:
    """What a mode asks of the actuators: propeller rev/s and rudder angle (rad)."""

    n_rps: float
    delta_rad: float
    setpoint: Setpoint | None = None


STOP = Command(0.0, 0.0)


class Mode:
    """Base class of all modes."""

    number: ClassVar[ModeNumber]
    requires_position: ClassVar[bool] = False
    requires_target: ClassVar[bool] = False
    autonomous: ClassVar[bool] = False

    @property
    def name(self) -> str:
        """The mode's name as ground stations show it."""
        return self.number.name

    def can_enter(self, own_valid: bool, target_valid: bool) -> str | None:
        """None if the mode may be entered now, else the reason it may not."""
        if self.requires_position and not own_valid:
            return f"{self.name} needs a valid position and heading"
        if self.requires_target and not target_valid:
            return f"{self.name} needs a target"
        return None

    def enter(self, own: OwnShip | None) -> None:
        """Called once on entry."""

    def exit(self) -> None:
        """Called once on exit."""

    def update(self, inputs: ModeInputs) -> Command:
        """The command for this control step."""
        raise NotImplementedError


class HoldMode(Mode):
    """Propeller stopped, rudder centred."""

    number = ModeNumber.HOLD

    def update(self, inputs: ModeInputs) -> Command:
        """Always stop and centre."""
        return STOP


class ManualMode(Mode):
    """Propeller and rudder from the ground station's MANUAL_CONTROL; stale input stops."""

    number = ModeNumber.MANUAL

    def __init__(self, n_max_rps: float, rudder_max_rad: float, reverse_allowed: bool) -> None:
        self.n_max_rps = n_max_rps
        self.rudder_max_rad = rudder_max_rad
        self.reverse_allowed = reverse_allowed

    def update(self, inputs: ModeInputs) -> Command:
        """Scale the sticks to the actuators' ranges; no fresh input means stop and centre."""
        if inputs.manual_n_frac is None or inputs.manual_rudder_frac is None:
            return STOP
        throttle = max(-1.0, min(1.0, inputs.manual_n_frac))
        if not self.reverse_allowed:
            throttle = max(0.0, throttle)
        rudder = max(-1.0, min(1.0, inputs.manual_rudder_frac))
        return Command(throttle * self.n_max_rps, rudder * self.rudder_max_rad)


class FollowMode(Mode):
    """BOMPC (or the PID baseline) keeps the boat in the tracking zone astern of the target."""

    number = ModeNumber.FOLLOW
    requires_position = True
    requires_target = True
    autonomous = True

    def __init__(self, controller: object) -> None:
        self.controller = controller

    def enter(self, own: OwnShip | None) -> None:
        """Start the controller from the actuators as they are (no stale history)."""
        if own is not None:
            self.controller.reset(own)  # type: ignore[attr-defined]

    def update(self, inputs: ModeInputs) -> Command:
        """One controller step; without inputs (should not happen: failsafes guard) stop."""
        if inputs.own is None or inputs.target is None:
            return STOP
        sp: Setpoint = self.controller.step(inputs.own, inputs.target)  # type: ignore[attr-defined]
        if not (math.isfinite(sp.n_rps) and math.isfinite(sp.delta_rad)):
            return STOP
        return Command(sp.n_rps, sp.delta_rad, sp)
