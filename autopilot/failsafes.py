"""Failsafes as a table: condition → timeout → action → message.

After ArduPilot: one row per condition; raised is announced as "<Name> Failsafe" and the end
as "<Name> Failsafe Cleared". The table is data, so a test walks every row × mode without
sockets. Timeouts are parameters (FS_*), read at every check.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

from autopilot.modes import ModeNumber


class Action(enum.Enum):
    """What a raised failsafe does."""

    WARN = "warn"
    """Announce only."""
    HOLD = "hold"
    """Switch to HOLD (propeller stopped, rudder centred)."""


@dataclass(frozen=True, slots=True)
class Health:
    """One snapshot of everything the failsafes judge, taken at the control step."""

    now_s: float
    fix_age_s: float
    """Age of the last fix good enough for control (inf if none)."""
    fix_degraded: bool
    """A fix is there but worse than the configured quality, or only one antenna."""
    heading_age_s: float
    target_age_s: float
    actuator_age_s: float
    """Age of the last feedback frame from the STM32 board."""
    actuator_fault: bool
    """The board reports a fault bit, or its feedback disagrees with the setpoint."""
    gcs_age_s: float
    """Age of the last ground-station heartbeat (inf if none seen yet)."""
    gcs_seen: bool
    controller_failures: int
    """Consecutive controller steps that were held (failed or non-finite solve)."""
    fix_conflict: bool = False
    """The antennas' fixes disagree with the known baseline or the heading (a false fix)."""
    inputs_seen: frozenset[str] = frozenset({"gnss", "heading", "target", "actuator"})
    """Inputs heard at least once since start. A failsafe is for losing an input: before an
    input is first heard, the pre-arm checks and mode-entry checks say so instead."""


@dataclass(frozen=True, slots=True)
class Settings:
    """The FS_* parameters: the core builds it from their declaration (autopilot/params.py,
    consumer "failsafe"); these defaults are checked against the table by a test."""

    gnss_timeout_s: float = 1.5
    heading_timeout_s: float = 1.5
    target_timeout_s: float = 10.0
    actuator_timeout_s: float = 1.0
    actuator_disarm: bool = True
    gcs_timeout_s: float = 10.0
    gcs_action: Action = Action.HOLD
    resume_follow: bool = False
    controller_failures_max: int = 3


ALL_MODES = frozenset(ModeNumber)
AUTONOMOUS = frozenset({ModeNumber.FOLLOW})


@dataclass(frozen=True, slots=True)
class Failsafe:
    """One row of the table."""

    name: str
    condition: Callable[[Health, Settings], bool]
    action: Callable[[Settings], Action]
    applies_in: frozenset[ModeNumber]
    """Modes the action is taken in; in the others the failsafe is announced only."""
    timeout: str
    """The parameter or rule that sets the detection time (for the docs table)."""
    clears_when: str


def _hold(_: Settings) -> Action:
    return Action.HOLD


def _warn(_: Settings) -> Action:
    return Action.WARN


TABLE: tuple[Failsafe, ...] = (
    Failsafe("GNSS", lambda h, s: "gnss" in h.inputs_seen and h.fix_age_s > s.gnss_timeout_s,
             _hold, AUTONOMOUS,
             "FS_GNSS_TMO", "a usable fix again"),
    Failsafe("GNSS Degraded", lambda h, s: h.fix_age_s <= s.gnss_timeout_s and h.fix_degraded,
             _warn, frozenset(), "immediate", "RTK quality and both antennas back"),
    Failsafe("GNSS Conflict", lambda h, s: h.fix_conflict, _warn, frozenset(), "immediate",
             "a fix pair agreeing with the baseline and heading again"),
    Failsafe("Heading", lambda h, s: "heading" in h.inputs_seen
             and h.heading_age_s > s.heading_timeout_s, _hold, AUTONOMOUS,
             "FS_HDG_TMO", "a heading again"),
    Failsafe("Target", lambda h, s: "target" in h.inputs_seen
             and h.target_age_s > s.target_timeout_s, _hold, AUTONOMOUS,
             "FS_TGT_TMO", "target observations again"),
    Failsafe("Actuator", lambda h, s: ("actuator" in h.inputs_seen
                                       and h.actuator_age_s > s.actuator_timeout_s)
             or h.actuator_fault, _hold, ALL_MODES, "FS_ACT_TMO",
             "board feedback again, no fault"),
    Failsafe("GCS", lambda h, s: h.gcs_seen and h.gcs_age_s > s.gcs_timeout_s,
             lambda s: s.gcs_action, frozenset({ModeNumber.FOLLOW, ModeNumber.MANUAL}),
             "FS_GCS_TMO", "a ground-station heartbeat again"),
    Failsafe("Controller", lambda h, s: h.controller_failures >= s.controller_failures_max,
             _hold, AUTONOMOUS, "3 held steps", "a good controller step"),
)


@dataclass(frozen=True, slots=True)
class Event:
    """A failsafe raised or cleared."""

    name: str
    raised: bool
    action: Action
    message: str


class FailsafeMonitor:
    """Raises and clears the rows of the table; a row clears after ``clear_hold_s`` good."""

    def __init__(self, table: tuple[Failsafe, ...] = TABLE, clear_hold_s: float = 1.0) -> None:
        self.table = table
        self.clear_hold_s = clear_hold_s
        self.active: dict[str, Failsafe] = {}
        self._good_since: dict[str, float] = {}

    def update(self, health: Health, settings: Settings) -> list[Event]:
        """Evaluate every row; return what was raised or cleared in this step."""
        events: list[Event] = []
        for fs in self.table:
            bad = fs.condition(health, settings)
            if bad:
                self._good_since.pop(fs.name, None)
                if fs.name not in self.active:
                    self.active[fs.name] = fs
                    events.append(Event(fs.name, True, fs.action(settings),
                                        f"{fs.name} Failsafe"))
            elif fs.name in self.active:
                since = self._good_since.setdefault(fs.name, health.now_s)
                if health.now_s - since >= self.clear_hold_s:
                    del self.active[fs.name]
                    del self._good_since[fs.name]
                    events.append(Event(fs.name, False, fs.action(settings),
                                        f"{fs.name} Failsafe Cleared"))
        return events

    def holding(self, mode: ModeNumber, settings: Settings) -> list[str]:
        """Names of active failsafes whose action is HOLD in ``mode``."""
        return [fs.name for fs in self.active.values()
                if fs.action(settings) is Action.HOLD and mode in fs.applies_in]

    def is_active(self, name: str) -> bool:
        """True while the named failsafe is raised."""
        return name in self.active
