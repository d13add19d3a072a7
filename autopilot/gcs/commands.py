"""Commands (COMMAND_LONG / COMMAND_INT / SET_MODE) and the (empty) mission protocol.

Every command addressed to this component is acknowledged at once: a command this vehicle
does not implement gets MAV_RESULT_UNSUPPORTED, so QGroundControl does not retry it 3 × 3 s.
A refused request is MAV_RESULT_FAILED (the vehicle said no, e.g. a pre-arm check) or
MAV_RESULT_DENIED (bad parameters), with the reason in a STATUSTEXT. A requested message
follows its ACCEPTED ack immediately.

The vehicle has no missions: MISSION_REQUEST_LIST gets MISSION_COUNT 0 for any mission type,
an upload (MISSION_COUNT > 0) is refused with MAV_MISSION_UNSUPPORTED, and clearing is acked.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import structlog

from autopilot.gcs import dialect as mavlink
from autopilot.gcs.transport import Channel, Message
from autopilot.gcs.vehicle import Vehicle
from autopilot.params import ParamStore

log = structlog.get_logger(__name__)

ARM_FORCE_MAGIC = 2989
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that arms past the checks: ArduPilot's
magic_force_arm_value (GCS_MAVLink/GCS.h), what QGC's Vehicle::forceArm sends."""
DISARM_FORCE_MAGIC = 21196
"""ArduPilot's magic_force_disarm_value; the MAVLink spec's force value for both directions."""
RESULT_NAMES = {
    mavlink.MAV_RESULT_ACCEPTED: "ACCEPTED", mavlink.MAV_RESULT_DENIED: "DENIED",
    mavlink.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED", mavlink.MAV_RESULT_FAILED: "FAILED",
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
}


@dataclass(frozen=True, slots=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised: params 5-7 are x, y, z for COMMAND_INT."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int
    is_int: bool = False

    @classmethod
    def from_message(cls, msg: Message) -> Command:
        """Build from a decoded COMMAND_LONG or COMMAND_INT."""
        hdr = msg.get_header()
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                 msg.z)
            return cls(msg.command, p, hdr.srcSystem, hdr.srcComponent, True)
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
             msg.param7)
        return cls(msg.command, p, hdr.srcSystem, hdr.srcComponent, False)


@dataclass(slots=True)
class Outcome:
    """A command's result: the MAV_RESULT, the operator-facing text, messages to follow."""

    result: int
    text: str = ""
    severity: int = mavlink.MAV_SEVERITY_WARNING
    follow_up: list[Message] = field(default_factory=list)
    takes_control: bool = False
    """True for an accepted control command: its sender becomes the active GCS."""


class CommandContext(Protocol):
    """What command handling needs from the link."""

    vehicle: Vehicle
    params: ParamStore

    def request_message(self, channel: Channel, msg_id: int,
                        params: tuple[float, ...]) -> list[Message] | None:
        """The message(s) REQUEST_MESSAGE asks for, or None if it cannot be produced."""
        ...

    def set_message_interval(self, channel: Channel, msg_id: int, interval_us: float,
                             all_channels: bool) -> tuple[bool, str]:
        """Apply SET_MESSAGE_INTERVAL; (ok, reason)."""
        ...

    def message_interval_us(self, channel: Channel, msg_id: int) -> int:
        """The current interval of a stream on a channel (-1 off, 0 not a stream)."""
        ...

    def set_follow_override(self, sysid: int | None) -> None:
        """Follow `sysid` regardless of FOLL_SYSID (None: back to FOLL_SYSID)."""
        ...


def _mode_name(vehicle: Vehicle, number: int) -> str | None:
    for n, name in vehicle.modes():
        if n == number:
            return name
    return None


def _as_int(x: float) -> int | None:
    """A float parameter that must hold an integer, or None."""
    if not math.isfinite(x) or x != math.floor(x):
        return None
    return int(x)


class CommandHandler:
    """Executes commands against the vehicle; returns an Outcome per command."""

    def __init__(self, ctx: CommandContext) -> None:
        self.ctx = ctx
        self._table: dict[int, Callable[[Channel, Command], Outcome]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            mavlink.MAV_CMD_DO_FOLLOW: self._do_follow,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._do_change_speed,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._request_protocol_version,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._get_home_position,
        }

    @property
    def supported(self) -> frozenset[int]:
        """The MAV_CMD ids this vehicle implements."""
        return frozenset(self._table)

    def execute(self, channel: Channel, cmd: Command) -> Outcome:
        """Run one command; unknown commands are UNSUPPORTED, vehicle errors FAILED."""
        handler = self._table.get(cmd.command)
        if handler is None:
            return Outcome(mavlink.MAV_RESULT_UNSUPPORTED)
        try:
            return handler(channel, cmd)
        except Exception:
            log.exception("gcs_command_failed", command=cmd.command)
            return Outcome(mavlink.MAV_RESULT_FAILED, "Command failed: internal error",
                           mavlink.MAV_SEVERITY_ERROR)

    # --- arming and modes ------------------------------------------------------------

    def _arm_disarm(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 2989 or 21196 force."""
        p1 = cmd.params[0]
        if p1 not in (0.0, 1.0):
            return Outcome(mavlink.MAV_RESULT_DENIED, f"Arm: param1 must be 0 or 1, got {p1:g}")
        arm = p1 == 1.0
        force = cmd.params[1] in (float(ARM_FORCE_MAGIC), float(DISARM_FORCE_MAGIC))
        ok, _reason = self.ctx.vehicle.request_arm(arm, force)
        if ok:
            return Outcome(mavlink.MAV_RESULT_ACCEPTED, takes_control=True)
        return Outcome(mavlink.MAV_RESULT_FAILED)  # the vehicle announced why (Vehicle protocol)

    def change_mode(self, base_mode: float, custom_mode: float) -> Outcome:
        """Shared by MAV_CMD_DO_SET_MODE and the SET_MODE message."""
        base = _as_int(base_mode)
        if base is None or not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome(mavlink.MAV_RESULT_DENIED,
                           "Mode change refused: only custom modes (base_mode flag 1)")
        number = _as_int(custom_mode)
        name = _mode_name(self.ctx.vehicle, number) if number is not None else None
        if number is None or name is None:
            return Outcome(mavlink.MAV_RESULT_DENIED,
                           f"Mode change refused: unknown mode {custom_mode:g}")
        ok, _reason = self.ctx.vehicle.request_mode(number)
        if ok:
            return Outcome(mavlink.MAV_RESULT_ACCEPTED, takes_control=True)
        return Outcome(mavlink.MAV_RESULT_FAILED)  # the vehicle announced why (Vehicle protocol)

    def _do_set_mode(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_DO_SET_MODE: param1 base mode (custom flag), param2 custom mode."""
        return self.change_mode(cmd.params[0], cmd.params[1])

    # --- following and speed ---------------------------------------------------------

    def _do_follow(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_DO_FOLLOW: param1 system id to follow, 0 = stop following."""
        sysid = _as_int(cmd.params[0])
        if sysid is None or not 0 <= sysid <= 255:
            return Outcome(mavlink.MAV_RESULT_DENIED, "Follow: system id must be 0..255")
        ok, reason = self.ctx.vehicle.set_follow_sysid(sysid)
        if not ok:
            return Outcome(mavlink.MAV_RESULT_FAILED, f"Follow {sysid} refused: {reason}")
        self.ctx.set_follow_override(sysid if sysid > 0 else None)
        return Outcome(mavlink.MAV_RESULT_ACCEPTED, takes_control=True)

    def _do_change_speed(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_DO_CHANGE_SPEED: param2 speed limit (m/s); -1 no change, -2 default."""
        speed = cmd.params[1]
        if speed == -1.0:
            return Outcome(mavlink.MAV_RESULT_ACCEPTED)
        if speed == -2.0:
            speed = float(self.ctx.params.get("SPD_MAX"))  # back to the default limit
        elif not (math.isfinite(speed) and speed >= 0.0):
            return Outcome(mavlink.MAV_RESULT_DENIED, f"Speed: {speed:g} m/s is not a limit")
        ok, reason = self.ctx.vehicle.set_speed_limit(speed)
        if not ok:
            return Outcome(mavlink.MAV_RESULT_FAILED, f"Speed change refused: {reason}")
        return Outcome(mavlink.MAV_RESULT_ACCEPTED, takes_control=True)

    # --- messages --------------------------------------------------------------------

    def _set_message_interval(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_SET_MESSAGE_INTERVAL: param1 id, param2 µs (-1 off, 0 default), p7 target."""
        msg_id = _as_int(cmd.params[0])
        interval = cmd.params[1]
        if msg_id is None or not math.isfinite(interval) or interval < -1:
            return Outcome(mavlink.MAV_RESULT_DENIED)
        all_channels = _as_int(cmd.params[6]) == 2
        ok, reason = self.ctx.set_message_interval(channel, msg_id, interval, all_channels)
        if not ok:  # tools probe many ids: the ack says enough, no STATUSTEXT
            log.info("gcs_message_interval_denied", msg_id=msg_id, reason=reason)
            return Outcome(mavlink.MAV_RESULT_DENIED)
        return Outcome(mavlink.MAV_RESULT_ACCEPTED)

    def _get_message_interval(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_GET_MESSAGE_INTERVAL: ack, then MESSAGE_INTERVAL."""
        msg_id = _as_int(cmd.params[0])
        if msg_id is None or not 0 <= msg_id <= 0xFFFF:
            return Outcome(mavlink.MAV_RESULT_DENIED)
        interval = self.ctx.message_interval_us(channel, msg_id)
        return Outcome(mavlink.MAV_RESULT_ACCEPTED, follow_up=[
            mavlink.MAVLink_message_interval_message(message_id=msg_id, interval_us=interval)])

    def _request_message(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_REQUEST_MESSAGE: ack ACCEPTED then the message, or DENIED if not served."""
        msg_id = _as_int(cmd.params[0])
        if msg_id is None:
            return Outcome(mavlink.MAV_RESULT_DENIED)
        msgs = self.ctx.request_message(channel, msg_id, cmd.params[1:])
        if msgs is None:
            return Outcome(mavlink.MAV_RESULT_DENIED)
        return Outcome(mavlink.MAV_RESULT_ACCEPTED, follow_up=msgs)

    def _request_capabilities(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (deprecated; MAVSDK 1 uses it)."""
        msgs = self.ctx.request_message(channel, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, ())
        return Outcome(mavlink.MAV_RESULT_ACCEPTED, follow_up=msgs or [])


    def _get_home_position(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_GET_HOME_POSITION: ACCEPTED and HOME_POSITION; FAILED before home is set.

        ArduPilot answers FAILED while it has no home (GCS_Common.cpp); MAVProxy asks every
        few seconds until it has one.
        """
        msgs = self.ctx.request_message(channel, mavlink.MAVLINK_MSG_ID_HOME_POSITION, ())
        if not msgs:
            return Outcome(mavlink.MAV_RESULT_FAILED)
        return Outcome(mavlink.MAV_RESULT_ACCEPTED, follow_up=msgs)

    def _request_protocol_version(self, channel: Channel, cmd: Command) -> Outcome:
        """MAV_CMD_REQUEST_PROTOCOL_VERSION (deprecated for REQUEST_MESSAGE 300)."""
        msgs = self.ctx.request_message(channel, mavlink.MAVLINK_MSG_ID_PROTOCOL_VERSION, ())
        return Outcome(mavlink.MAV_RESULT_ACCEPTED, follow_up=msgs or [])


def command_ack(cmd: Command, result: int) -> Message:
    """COMMAND_ACK addressed to the command's sender."""
    return mavlink.MAVLink_command_ack_message(
        command=cmd.command, result=result, progress=0, result_param2=0,
        target_system=cmd.source_system, target_component=cmd.source_component)


# --- missions ---------------------------------------------------------------------------

MISSION_WRITES: frozenset[int] = frozenset({
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT,
    mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_WRITE_PARTIAL_LIST,
    mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
})


def mission_ack(msg: Message, result: int) -> Message:
    """MISSION_ACK to the sender of `msg`, echoing its mission_type."""
    hdr = msg.get_header()
    return mavlink.MAVLink_mission_ack_message(
        target_system=hdr.srcSystem, target_component=hdr.srcComponent, type=result,
        mission_type=getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION))


def mission_reply(msg: Message) -> Message | None:
    """The answer to a mission-protocol message for a vehicle with no mission storage."""
    mid = msg.get_msgId()
    hdr = msg.get_header()
    if mid == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
        return mavlink.MAVLink_mission_count_message(
            target_system=hdr.srcSystem, target_component=hdr.srcComponent, count=0,
            mission_type=msg.mission_type)
    if mid == mavlink.MAVLINK_MSG_ID_MISSION_COUNT:
        ok = msg.count == 0  # uploading an empty plan is the same as clearing it
        return mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED if ok
                           else mavlink.MAV_MISSION_UNSUPPORTED)
    if mid == mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL:
        return mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED)
    if mid in (mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST):
        return mission_ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)
    if mid in (mavlink.MAVLINK_MSG_ID_MISSION_ITEM, mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT,
               mavlink.MAVLINK_MSG_ID_MISSION_WRITE_PARTIAL_LIST):
        return mission_ack(msg, mavlink.MAV_MISSION_UNSUPPORTED)
    return None


MISSION_IDS: frozenset[int] = frozenset({
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_MISSION_COUNT,
    mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST, mavlink.MAVLINK_MSG_ID_MISSION_ITEM,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_WRITE_PARTIAL_LIST,
})
