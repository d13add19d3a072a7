"""A refused arm or mode change is announced once, by the vehicle; the link only acks it."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import development as mavlink

from autopilot.config import param_defaults, parse_config
from autopilot.gcs.commands import Command
from autopilot.gcs.link import GcsLink
from autopilot.params import ParamStore
from autopilot.vehicle import VehicleCore
from mpc.vessel import load_vessel


def _pair() -> tuple[VehicleCore, GcsLink, list[tuple[int, str]]]:
    """The daemon's core behind a ground-station link, its announcements recorded."""
    cfg = parse_config("")
    store = ParamStore(defaults=param_defaults(cfg))
    said: list[tuple[int, str]] = []
    core = VehicleCore(cfg, load_vessel("dtmb5415"), store,
                       announce=lambda sev, text: said.append((sev, text)))
    return core, GcsLink(core, store, []), said


def _command(number: int, *params: float) -> Command:
    p: Any = (*params, *[0.0] * (7 - len(params)))
    return Command(number, p, 255, 190)


def test_refused_arm_is_announced_once_by_the_vehicle() -> None:
    """No fix, no board: FAILED ack with no text of its own; one CRITICAL "PreArm: ..."."""
    _core, link, said = _pair()
    out = link.commands.execute(None, _command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert out.result == mavlink.MAV_RESULT_FAILED and out.text == ""
    assert said == [(mavlink.MAV_SEVERITY_CRITICAL, "PreArm: no GNSS fix, no actuator link")]


def test_refused_mode_change_is_announced_once_by_the_vehicle() -> None:
    """FOLLOW without a position: FAILED with no text of its own; the vehicle says why once."""
    _core, link, said = _pair()
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    out = link.commands.execute(None, _command(mavlink.MAV_CMD_DO_SET_MODE, custom, 6))
    assert out.result == mavlink.MAV_RESULT_FAILED and out.text == ""
    assert said == [(mavlink.MAV_SEVERITY_WARNING,
                     "Mode change to FOLLOW failed: FOLLOW needs a valid position and heading")]
