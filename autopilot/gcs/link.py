"""The ground-station link: MAVLink 2 to QGroundControl, MAVProxy, MAVSDK, over UDP/TCP/serial.

The daemon builds one `GcsLink` with its `Vehicle` (autopilot/gcs/vehicle.py), its
`ParamStore` and the endpoint strings from config.toml, and runs `await link.run()` in its
TaskGroup; cancelling that task closes every socket, persists the signing timestamp and
closes the telemetry log. Everything else happens inside:

- every channel (one per ground station) gets HEARTBEAT at 1 Hz and the telemetry streams at
  the SR_* rates (SET_MESSAGE_INTERVAL changes them for the requesting link);
- parameters, commands and missions are answered to the sender (gcs.params, gcs.commands);
- `send_statustext` announces to every ground station (long text chunked per the spec);
- GLOBAL_POSITION_INT / FOLLOW_TARGET from the followed system go to the vehicle, filtered
  with ArduPilot's FOLL_SYSID semantics (`FollowFilter`);
- MANUAL_CONTROL is forwarded only from the *active* ground station: the first one whose
  HEARTBEAT arrives, replaced by any ground station that gets a control command accepted
  (arm/disarm, mode, follow, speed), or by the next one heard once the active one has been
  silent for FS_GCS_TMO.

All time is the event loop's (`loop.time()`); only the signing timestamp and the tlog use
the injected `wall_clock`, as their formats require.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import structlog

from autopilot.gcs import dialect as mavlink
from autopilot.gcs import streams
from autopilot.gcs.commands import (
    MISSION_IDS,
    MISSION_WRITES,
    Command,
    CommandHandler,
    Outcome,
    command_ack,
    mission_ack,
    mission_reply,
)
from autopilot.gcs.params import ParamProtocol
from autopilot.gcs.signing import Signing, SigningKeyError
from autopilot.gcs.streams import VersionInfo
from autopilot.gcs.tlog import TlogWriter
from autopilot.gcs.transport import (
    Channel,
    ChannelHost,
    Endpoint,
    EndpointError,
    LinkEndpoint,
    Message,
    TokenBucket,
    make_endpoint,
)
from autopilot.gcs.vehicle import (
    MODE_FOLLOW,
    MODE_HOLD,
    MODE_MANUAL,
    GnssReceiver,
    SensorHealth,
    TargetInfo,
    TargetReport,
    Telemetry,
    Vehicle,
)
from autopilot.params import ParamStore

__all__ = [
    "MODE_FOLLOW", "MODE_HOLD", "MODE_MANUAL", "EndpointError", "FollowFilter", "GcsLink",
    "GnssReceiver", "LinkEndpoint", "SensorHealth", "SigningKeyError", "TargetInfo",
    "TargetReport", "Telemetry", "Vehicle", "VersionInfo",
]

log = structlog.get_logger(__name__)

STATUSTEXT_LEN = 50
STATUSTEXT_MAX = 50 * 10 - 1
"""Longer announcements are cut, so at most ten chunks (the last one NUL-terminated)."""
STATUSTEXT_DEDUP_S = 2.0
"""The same text within this window is sent once (a caller polling a refused request)."""
TARGET_FORGET_S = 10.0
SIGNING_PERSIST_S = 30.0
HOUSEKEEPING_S = 1.0
STREAM_TICK_MAX_S = 0.05
LOG_EVERY_S = 5.0
STATUSTEXT_KIND_RATE_HZ, STATUSTEXT_KIND_BURST = 0.5, 3.0
"""STATUSTEXTs of one kind (the text after its last ':', else the whole text) sent a second
and in a burst; CRITICAL and above always go. The next one sent says how many were held."""
PARAM_LIST_UNTRUSTED_S = 10.0
"""An untrusted peer's PARAM_REQUEST_LIST is served at most this often per channel..."""
PARAM_LIST_UNTRUSTED_ALL_S = 1.0
"""...and at most this often over all untrusted peers (each costs a reply per parameter)."""
MANUAL_AXIS_INVALID = 32767
"""MANUAL_CONTROL's INT16_MAX: "this axis is invalid" (not used by the sender)."""


class FollowFilter:
    """ArduPilot FOLL_SYSID semantics: a fixed id, or 0 = lock on the first seen, forget at 10 s."""

    def __init__(self, forget_after_s: float = TARGET_FORGET_S) -> None:
        self.forget_after_s = forget_after_s
        self.locked: int | None = None
        self._last_s = -math.inf

    def accept(self, sysid: int, now_s: float, wanted: int) -> bool:
        """True if a report from `sysid` is the target's (`wanted` = FOLL_SYSID or override)."""
        if wanted > 0:
            self.locked = wanted
            if sysid != wanted:
                return False
            self._last_s = now_s
            return True
        if self.locked is not None and now_s - self._last_s > self.forget_after_s:
            log.info("follow_target_forgotten", sysid=self.locked)
            self.locked = None
        if self.locked is None:
            self.locked = sysid
            log.info("follow_target_locked", sysid=sysid)
        if sysid != self.locked:
            return False
        self._last_s = now_s
        return True

    def reset(self) -> None:
        """Forget the locked system."""
        self.locked = None
        self._last_s = -math.inf


def _yaw_from_quaternion(q: Sequence[float]) -> float:
    """Heading (rad, clockwise from north) from a NED attitude quaternion (w, x, y, z).

    NaN (not sent) unless the quaternion is finite and non-zero; it is normalised first,
    as the formula assumes a unit quaternion.
    """
    norm = math.hypot(*q)
    if not math.isfinite(norm) or norm == 0.0:
        return math.nan
    w, x, y, z = (c / norm for c in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)) % (2.0 * math.pi)


def _wake_future(fut: asyncio.Future[None]) -> None:
    """Timer callback: resolve a sleeper's future unless it is already done."""
    if not fut.done():
        fut.set_result(None)


def _finite_or_nan(value: float) -> float:
    """A received float field, or NaN ("not sent", as TargetReport has it) if not finite."""
    return value if math.isfinite(value) else math.nan


def _manual_axis(raw: int) -> float:
    """A MANUAL_CONTROL axis scaled to [-1, 1]; INT16_MAX (axis invalid, unused) reads as 0.

    0 rather than NaN: VehicleCore takes the larger of y and r as the rudder and ignores a
    sample whose throttle or rudder is not finite, so an unused axis must be neutral.
    """
    if raw == MANUAL_AXIS_INVALID:
        return 0.0
    return max(-1.0, min(1.0, raw / 1000.0))


def target_report(msg: Message, now_s: float) -> TargetReport | None:
    """A TargetReport from GLOBAL_POSITION_INT or FOLLOW_TARGET (None without a position)."""
    hdr = msg.get_header()
    if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        hdg = math.nan if msg.hdg == 65535 else math.radians(msg.hdg / 100.0)
        return TargetReport(
            t_s=now_s, system_id=hdr.srcSystem, component_id=hdr.srcComponent,
            source="GLOBAL_POSITION_INT", lat_deg=msg.lat / 1e7, lon_deg=msg.lon / 1e7,
            alt_m=msg.alt / 1000.0, vel_n_mps=msg.vx / 100.0, vel_e_mps=msg.vy / 100.0,
            vel_d_mps=msg.vz / 100.0, heading_rad=hdg, sender_time_ms=msg.time_boot_ms)
    caps = msg.est_capabilities
    if not caps & 1:
        return None
    vel = [_finite_or_nan(v) for v in msg.vel] if caps & 2 else [math.nan] * 3
    heading = _yaw_from_quaternion(msg.attitude_q) if caps & 8 else math.nan
    # lat/lon are int32 degE7, so always finite; their range is judged by the daemon
    # (drivers.mavlink_target.observation_from_report), as for GLOBAL_POSITION_INT.
    return TargetReport(
        t_s=now_s, system_id=hdr.srcSystem, component_id=hdr.srcComponent,
        source="FOLLOW_TARGET", lat_deg=msg.lat / 1e7, lon_deg=msg.lon / 1e7,
        alt_m=_finite_or_nan(msg.alt),
        vel_n_mps=vel[0], vel_e_mps=vel[1], vel_d_mps=vel[2], heading_rad=heading,
        sender_time_ms=int(msg.timestamp) & 0xFFFFFFFF)


FTP_OP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 7
_FTP_HEADER = struct.Struct("<HBBBBBBI")


def ftp_nak(request: bytes) -> list[int]:
    """The 251-byte FTP payload NAKing `request` with UnknownCommand (MAVLink FTP header)."""
    seq, session, opcode = struct.unpack_from("<HBB", request.ljust(4, b"\0"))
    header = _FTP_HEADER.pack((seq + 1) & 0xFFFF, session, FTP_OP_NAK, 1, opcode, 0, 0, 0)
    return list((header + bytes([FTP_ERR_UNKNOWN_COMMAND])).ljust(251, b"\0"))


class GcsLink:
    """MAVLink to every configured ground station, serving one `Vehicle` and its parameters."""

    def __init__(
        self,
        vehicle: Vehicle,
        params: ParamStore,
        endpoints: Sequence[str | LinkEndpoint] = ("udpin:0.0.0.0:14550",),
        *,
        component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
        signing_key_path: Path | None = None,
        signing_timestamp_path: Path | None = None,
        unsigned_target_ok: bool = False,
        tlog_path: Path | None = None,
        wall_clock: Callable[[], float] = time.time,
        version: VersionInfo | None = None,
        udp_peer_timeout_s: float = 30.0,
        max_udp_peers: int = 8,
    ) -> None:
        self.vehicle = vehicle
        self.params = params
        self.system_id = int(vehicle.system_id)
        self.component_id = component_id
        self.specs = [e if isinstance(e, LinkEndpoint) else LinkEndpoint.parse(e)
                      for e in endpoints]
        self.signing = Signing(signing_key_path, wall_clock, signing_timestamp_path,
                               unsigned_target_ok=unsigned_target_ok)
        self.version = version or VersionInfo()
        self.udp_peer_timeout_s = udp_peer_timeout_s
        self._wall_clock = wall_clock
        self._tlog_path = tlog_path
        self.tlog: TlogWriter | None = None
        self.channels: list[Channel] = []
        self.endpoints: list[Endpoint] = []
        self._max_udp_peers = max_udp_peers
        self.stats: Counter[str] = Counter()
        self.follow = FollowFilter()
        self._follow_override: int | None = None
        self.active_gcs: int | None = None
        self._gcs_seen: dict[int, float] = {}
        self._boot_s = 0.0
        self._last_state: tuple[bool, int] | None = None
        self._stream_wake: asyncio.Future[None] | None = None
        self.home: tuple[float, float, float] | None = None
        """(lat, lon, alt) set at the first position fix and again at each arming."""
        self._statustext_id = 0
        self._recent_texts: dict[str, float] = {}
        self._text_kinds: dict[str, tuple[TokenBucket, list[int]]] = {}
        self._param_list_s: dict[int, float] = {}
        self._param_list_any_s = -math.inf
        self._last_log: dict[str, float] = {}
        self._last_persist_s = -math.inf
        self._opened = False
        self._closed = False
        self._serve_task: asyncio.Task[None] | None = None
        self.param_protocol = ParamProtocol(params, self.system_id, component_id,
                                            self.broadcast, self.send_statustext)
        self.commands = CommandHandler(self)
        self._handlers: dict[int, Callable[[Channel, Message], None]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
                lambda ch, m: self.param_protocol.handle_request_read(ch.send, m),
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._on_command,
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL: self._on_manual_control,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._on_target,
            mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET: self._on_target,
            mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: self._on_ftp,
        }
        for mid in MISSION_IDS:
            self._handlers[mid] = self._on_mission

    # --- lifetime --------------------------------------------------------------------

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    async def open(self) -> None:
        """Open the telemetry log and bind/connect every endpoint (OSError names the one)."""
        if self._opened:
            return
        self._opened = True
        self._boot_s = self._now()
        if self._tlog_path is not None:
            self.tlog = TlogWriter(self._tlog_path, self._wall_clock,
                                   on_problem=self._on_tlog_problem)
        host = ChannelHost(self._make_channel, self._drop_channel, self._now)
        try:
            for spec in self.specs:
                ep = make_endpoint(spec, host, self._max_udp_peers)
                await ep.open()
                self.endpoints.append(ep)
                log.info("gcs_endpoint_open", endpoint=str(spec), local=ep.local_address)
        except BaseException:
            await self.aclose()
            raise

    async def serve(self) -> None:
        """Run the streams, housekeeping and reconnect loops until cancelled."""
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._stream_loop(), name="gcs-streams")
            tg.create_task(self._housekeeping_loop(), name="gcs-housekeeping")
            for ep in self.endpoints:
                tg.create_task(ep.serve(), name=f"gcs-{ep.spec}")

    async def run(self) -> None:
        """Open, serve until cancelled, then close: the daemon's TaskGroup entry point."""
        await self.open()
        try:
            await self.serve()
        finally:
            await self.aclose()

    async def aclose(self) -> None:
        """Close every endpoint, persist the signing timestamp, close the telemetry log."""
        if self._closed:
            return
        self._closed = True
        for ep in self.endpoints:
            try:
                ep.close()
            except Exception:
                log.exception("gcs_endpoint_close_failed", endpoint=str(ep.spec))
        self.signing.persist()
        if self.tlog is not None:
            self.tlog.close()
        log.info("gcs_closed", **dict(self.stats))

    async def __aenter__(self) -> GcsLink:
        """Open and start serving in a background task (for tests and tools)."""
        await self.open()
        self._serve_task = asyncio.create_task(self.serve(), name="gcs-link")
        return self

    async def __aexit__(self, *exc: object) -> None:
        """Stop serving and close."""
        if self._serve_task is not None:
            self._serve_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._serve_task
        await self.aclose()

    def local_address(self, index: int = 0) -> tuple[str, int] | None:
        """The bound (host, port) of endpoint `index` (useful with port 0)."""
        return self.endpoints[index].local_address

    # --- channels --------------------------------------------------------------------

    def _make_channel(self, name: str, write: Callable[[bytes], None],
                      congested: Callable[[], bool] | None) -> Channel:
        ch = Channel(name, write, self.signing, self.system_id, self.component_id,
                     self._on_message, self.tlog, self._now(), congested)
        self.channels.append(ch)
        self._wake_streams()
        return ch

    def _drop_channel(self, ch: Channel) -> None:
        if ch in self.channels:
            self.channels.remove(ch)

    def broadcast(self, msg: Message) -> None:
        """Send a message on every channel; the telemetry log records it once."""
        logged = False
        for ch in list(self.channels):
            logged = ch.send(msg, log=not logged) or logged

    # --- announcements ---------------------------------------------------------------

    def send_statustext(self, severity: int, text: str) -> None:
        """Announce `text` (MAV_SEVERITY_*) to every ground station, chunked if over 50 chars."""
        now = self._now()
        last = self._recent_texts.get(text)
        if last is not None and now - last < STATUSTEXT_DEDUP_S:
            return
        self._recent_texts = {t: s for t, s in self._recent_texts.items()
                              if now - s < STATUSTEXT_DEDUP_S}
        self._recent_texts[text] = now
        if severity > mavlink.MAV_SEVERITY_CRITICAL:
            kind = text.rsplit(":", 1)[-1].strip()
            if len(self._text_kinds) > 256:
                self._text_kinds.clear()
            bucket, held = self._text_kinds.setdefault(
                kind, (TokenBucket(STATUSTEXT_KIND_RATE_HZ, STATUSTEXT_KIND_BURST), [0]))
            if not bucket.take(now):
                held[0] += 1
                self.stats["statustext_held"] += 1
                return
            if held[0]:
                text, held[0] = f"{text} (+{held[0]} like it)", 0
        log.info("statustext", severity=severity, text=text)
        for m in self.statustext_messages(severity, text):
            self.broadcast(m)

    def statustext_messages(self, severity: int, text: str) -> list[Message]:
        """STATUSTEXT chunks: one with id 0 if it fits, else 50-byte chunks sharing an id."""
        data = text.encode("ascii", "replace")[:STATUSTEXT_MAX]
        severity = max(0, min(7, int(severity)))
        if len(data) <= STATUSTEXT_LEN:
            return [mavlink.MAVLink_statustext_message(severity=severity, text=data, id=0,
                                                       chunk_seq=0)]
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # a NUL in the text field marks the last chunk
        return [mavlink.MAVLink_statustext_message(severity=severity, text=c,
                                                   id=self._statustext_id, chunk_seq=i)
                for i, c in enumerate(chunks)]

    def _on_tlog_problem(self, problem: str) -> None:
        """The telemetry log failed: say so once, after the send in progress (logging only)."""
        log.error("logging_degraded", problem=problem)
        asyncio.get_running_loop().call_soon(
            self.send_statustext, mavlink.MAV_SEVERITY_WARNING, f"Logging degraded: {problem}")

    def _log_limited(self, key: str, event: str, **kw: object) -> None:
        now = self._now()
        if now - self._last_log.get(key, -math.inf) >= LOG_EVERY_S:
            self._last_log[key] = now
            log.warning(event, **kw)

    # --- receiving -------------------------------------------------------------------

    def _on_message(self, ch: Channel, msg: Message) -> None:
        """Route one decoded message: signing policy first, then its handler."""
        mid = msg.get_msgId()
        hdr = msg.get_header()
        self.stats["rx"] += 1
        if hdr.srcSystem == self.system_id and hdr.srcComponent == self.component_id:
            return  # our own packet reflected back by a router
        if mid == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING:
            self.stats["setup_signing_refused"] += 1
            self._log_limited("setup_signing", "gcs_setup_signing_refused", channel=ch.name,
                              sysid=hdr.srcSystem)
            self.send_statustext(mavlink.MAV_SEVERITY_WARNING,
                                 "SETUP_SIGNING refused: the key is set on the vehicle only")
            return
        handler = self._handlers.get(mid)
        if handler is None:
            return  # nothing acts on it, so signing has nothing to refuse
        ok, reason = self.signing.accepts(msg)
        if not ok:
            self._refuse_unauthenticated(ch, msg, reason)
            return
        if self.signing.enabled and not ch.trusted and getattr(msg, "_signed", False):
            ch.trust()
        try:
            handler(ch, msg)
        except Exception:
            self.stats["handler_errors"] += 1
            log.exception("gcs_handler_failed", msg=msg.get_type(), channel=ch.name)

    def _refuse_unauthenticated(self, ch: Channel, msg: Message, reason: str) -> None:
        """Refuse a message that needed a valid signature; answer what expects an answer."""
        mid = msg.get_msgId()
        hdr = msg.get_header()
        self.stats["refused_" + reason.split()[0]] += 1
        self._log_limited(f"unsigned:{ch.name}:{reason}", "gcs_refused_unsigned",
                          channel=ch.name, msg=msg.get_type(), sysid=hdr.srcSystem,
                          reason=reason, total=sum(self.signing.refused.values()))
        if mid in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT):
            if self._for_me(msg.target_system, msg.target_component):
                ch.send(command_ack(Command.from_message(msg), mavlink.MAV_RESULT_DENIED))
        elif mid == mavlink.MAVLINK_MSG_ID_SET_MODE:
            if msg.target_system == self.system_id:
                ch.send(self._set_mode_ack(msg, mavlink.MAV_RESULT_DENIED))
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_SET:
            self.param_protocol.refuse_set(msg, reason)
        elif mid in MISSION_WRITES and self._for_me(msg.target_system, msg.target_component):
            ch.send(mission_ack(msg, mavlink.MAV_MISSION_DENIED))

    def _for_me(self, target_system: int, target_component: int) -> bool:
        return target_system in (self.system_id, 0) and target_component in (
            self.component_id, mavlink.MAV_COMP_ID_ALL)

    def _on_param_request_list(self, ch: Channel, msg: Message) -> None:
        """The whole table (one reply per parameter): limited for a peer not yet trusted."""
        if not ch.trusted:
            now = self._now()
            key = id(ch)
            if (now - self._param_list_s.get(key, -math.inf) < PARAM_LIST_UNTRUSTED_S
                    or now - self._param_list_any_s < PARAM_LIST_UNTRUSTED_ALL_S):
                self.stats["param_list_limited"] += 1
                return
            if len(self._param_list_s) > 64:
                self._param_list_s.clear()
            self._param_list_s[key] = self._param_list_any_s = now
        self.param_protocol.handle_request_list(ch.send, msg)

    def _on_param_set(self, ch: Channel, msg: Message) -> None:
        """PARAM_SET: applied or refused, the resulting value is broadcast (gcs.params)."""
        self.param_protocol.handle_set(msg)

    def _on_heartbeat(self, ch: Channel, msg: Message) -> None:
        """A ground station's HEARTBEAT (signed, if signing is on) feeds the GCS failsafe."""
        if msg.type != mavlink.MAV_TYPE_GCS or not self.signing.is_authenticated(msg):
            return
        sysid = msg.get_srcSystem()
        now = self._now()
        timeout = float(self.params.get("FS_GCS_TMO"))
        if self.active_gcs is None or (
                sysid != self.active_gcs
                and now - self._gcs_seen.get(self.active_gcs, -math.inf) > timeout):
            if self.active_gcs != sysid:
                log.info("gcs_active", sysid=sysid, previous=self.active_gcs)
            self.active_gcs = sysid
        self._gcs_seen[sysid] = now
        if sysid == self.active_gcs:
            ch.trust()  # signed (if signing is on) and the station in control: served first
        self.vehicle.on_gcs_heartbeat(sysid, now)

    def _take_control(self, sysid: int) -> None:
        if self.active_gcs != sysid:
            log.info("gcs_active", sysid=sysid, previous=self.active_gcs, why="command")
            self.active_gcs = sysid

    def _on_command(self, ch: Channel, msg: Message) -> None:
        """COMMAND_LONG / COMMAND_INT: execute, STATUSTEXT if refused, ACK, follow-ups."""
        if not self._for_me(msg.target_system, msg.target_component):
            return
        cmd = Command.from_message(msg)
        outcome = self.commands.execute(ch, cmd)
        self._finish(ch, outcome, command_ack(cmd, outcome.result), cmd.source_system)
        log.info("gcs_command", command=cmd.command, result=outcome.result,
                 sysid=cmd.source_system, channel=ch.name)

    def _on_set_mode(self, ch: Channel, msg: Message) -> None:
        """The SET_MODE message (QGC's way): same rules as DO_SET_MODE, acked as command 11."""
        if msg.target_system != self.system_id:
            return
        outcome = self.commands.change_mode(msg.base_mode, msg.custom_mode)
        self._finish(ch, outcome, self._set_mode_ack(msg, outcome.result), msg.get_srcSystem())

    def _set_mode_ack(self, msg: Message, result: int) -> Message:
        hdr = msg.get_header()
        return mavlink.MAVLink_command_ack_message(
            command=mavlink.MAVLINK_MSG_ID_SET_MODE, result=result, progress=0,
            result_param2=0, target_system=hdr.srcSystem, target_component=hdr.srcComponent)

    def _finish(self, ch: Channel, outcome: Outcome, ack: Message, sender: int) -> None:
        if outcome.text:
            self.send_statustext(outcome.severity, outcome.text)
        ch.send(ack)
        for m in outcome.follow_up:
            ch.send(m)
        if outcome.takes_control and outcome.result == mavlink.MAV_RESULT_ACCEPTED:
            self._take_control(sender)
            ch.trust()
        self._emit_state_if_changed()

    def _on_manual_control(self, ch: Channel, msg: Message) -> None:
        """MANUAL_CONTROL from the active GCS only, each axis scaled and clamped to [-1, 1]."""
        if msg.target != self.system_id:
            return
        sysid = msg.get_srcSystem()
        if sysid != self.active_gcs:
            self.stats["manual_control_ignored"] += 1
            self._log_limited(f"manual:{sysid}", "gcs_manual_control_ignored", sysid=sysid,
                              active=self.active_gcs)
            return
        self.vehicle.manual_control(_manual_axis(msg.x), _manual_axis(msg.y),
                                    _manual_axis(msg.z), _manual_axis(msg.r), sysid, self._now())

    def _on_target(self, ch: Channel, msg: Message) -> None:
        """GLOBAL_POSITION_INT / FOLLOW_TARGET from the followed system to the vehicle."""
        sysid = msg.get_srcSystem()
        if sysid == self.system_id:
            return
        now = self._now()
        wanted = self._follow_override or int(self.params.get("FOLL_SYSID"))
        if not self.follow.accept(sysid, now, wanted):
            return
        report = target_report(msg, now)
        if report is not None:
            self.stats["target_reports"] += 1
            self.vehicle.on_target_message(report)

    def _on_ftp(self, ch: Channel, msg: Message) -> None:
        """MAVLink FTP is not offered (no capability bit): NAK at once so tools fall back.

        MAVProxy tries FTP for the parameter download regardless of capabilities; without an
        answer it waits for two time-outs before using PARAM_REQUEST_LIST.
        """
        if msg.target_system not in (self.system_id, 0):
            return
        hdr = msg.get_header()
        ch.send(mavlink.MAVLink_file_transfer_protocol_message(
            target_network=0, target_system=hdr.srcSystem, target_component=hdr.srcComponent,
            payload=ftp_nak(bytes(msg.payload))))

    def _on_mission(self, ch: Channel, msg: Message) -> None:
        """The mission protocol of a vehicle without missions."""
        if not self._for_me(msg.target_system, msg.target_component):
            return
        reply = mission_reply(msg)
        if reply is not None:
            ch.send(reply)

    # --- CommandContext --------------------------------------------------------------

    def set_follow_override(self, sysid: int | None) -> None:
        """Follow `sysid` regardless of FOLL_SYSID; None returns to FOLL_SYSID."""
        self._follow_override = sysid
        self.follow.reset()

    def request_message(self, channel: Channel, msg_id: int,
                        params: tuple[float, ...]) -> list[Message] | None:
        """The message(s) MAV_CMD_REQUEST_MESSAGE asks for, or None if not served."""
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [streams.autopilot_version(self.version)]
        if msg_id == mavlink.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return [streams.protocol_version()]
        if msg_id == mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES:
            index = int(params[0]) if params and math.isfinite(params[0]) else 0
            return streams.available_modes(self.vehicle.modes(), index) or None
        if msg_id == mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR:
            return [mavlink.MAVLink_available_modes_monitor_message(seq=0)]
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            self._update_home()
            return self.home_messages() or None
        stream = streams.STREAM_BY_ID.get(msg_id)
        if stream is None:
            return None
        msgs = stream.build(self._snapshot())
        return msgs or None

    def set_message_interval(self, channel: Channel, msg_id: int, interval_us: float,
                             all_channels: bool) -> tuple[bool, str]:
        """Override a stream's rate on the requesting channel (or all, for target 2)."""
        stream = streams.STREAM_BY_ID.get(msg_id)
        if stream is None:
            return False, f"message {msg_id} is not streamed"
        if stream.msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return False, "HEARTBEAT is fixed at 1 Hz"
        hz = streams.interval_to_hz(interval_us)
        for ch in self.channels if all_channels else [channel]:
            if hz is None:
                ch.rate_overrides.pop(msg_id, None)
            else:
                ch.rate_overrides[msg_id] = hz
        return True, ""

    def message_interval_us(self, channel: Channel, msg_id: int) -> int:
        """A stream's interval on a channel in µs (-1 off, 0 not a stream)."""
        stream = streams.STREAM_BY_ID.get(msg_id)
        if stream is None:
            return 0
        hz = streams.rate_hz(channel.rate_overrides, stream, self.params)
        return -1 if hz <= 0 else round(1e6 / min(hz, streams.MAX_RATE_HZ))

    # --- periodic work ---------------------------------------------------------------

    def _snapshot(self) -> streams.Snapshot:
        return streams.snapshot(self.vehicle, self._now(), self._boot_s, self.home)

    def home_messages(self) -> list[Message]:
        """HOME_POSITION for the current home ([] while it is not set)."""
        return streams.home_position_stream(self._snapshot())

    def _update_home(self, armed_now: bool = False) -> None:
        """Set home at the first valid position and at every arming (ArduPilot's rule).

        A new home is announced to every ground station at once.
        """
        if self.home is not None and not armed_now:
            return
        t = self.vehicle.telemetry()
        if math.isfinite(t.lat_deg) and math.isfinite(t.lon_deg):
            home = (t.lat_deg, t.lon_deg, t.alt_m if math.isfinite(t.alt_m) else 0.0)
            changed = home != self.home
            self.home = home
            if changed and self.channels:
                for m in self.home_messages():
                    self.broadcast(m)

    def _emit_state_if_changed(self) -> None:
        """Send HEARTBEAT and CURRENT_MODE at once when armed state or mode changed."""
        state = (bool(self.vehicle.armed), int(self.vehicle.custom_mode))
        if state == self._last_state:
            return
        first = self._last_state is None
        was_armed = self._last_state[0] if self._last_state is not None else False
        if state[0] and not was_armed:
            self._update_home(armed_now=True)
        self._last_state = state
        if first or not self.channels:
            return
        snap = self._snapshot()
        for m in streams.heartbeat(snap) + streams.current_mode(snap):
            self.broadcast(m)

    async def _stream_loop(self) -> None:
        """Send each channel's due streams; sleep until the next one is due.

        While a ground station is connected the loop wakes at least every
        `STREAM_TICK_MAX_S` (a rate change or a mode change shows within that). With none,
        there is nothing to send: a vehicle that announces its state changes
        (``add_state_listener``) wakes the loop when it arms, disarms or changes mode (home
        is taken at arming), and a new channel wakes it; in between it sleeps.
        """
        loop = asyncio.get_running_loop()
        subscribe = getattr(self.vehicle, "add_state_listener", None)
        if subscribe is not None:
            subscribe(self._wake_streams)
        while True:
            now = self._now()
            self.signing.tick()
            idle = subscribe is not None and not self.channels
            wake = math.inf if idle else now + STREAM_TICK_MAX_S
            try:
                self._emit_state_if_changed()
                self._send_due(now)
            except Exception:
                self.stats["stream_errors"] += 1
                self._log_limited("stream", "gcs_stream_failed", exc_info=True)
            for ch in self.channels:
                if ch.next_due:
                    wake = min(wake, min(ch.next_due.values()))
            fut: asyncio.Future[None] = loop.create_future()
            self._stream_wake = fut
            handle = (loop.call_at(loop.time() + max(0.001, wake - now), _wake_future, fut)
                      if math.isfinite(wake) else None)
            try:
                await fut
            finally:
                self._stream_wake = None
                if handle is not None:
                    handle.cancel()

    def _wake_streams(self) -> None:
        """The vehicle's state changed: let the stream loop send it now."""
        fut = self._stream_wake
        if fut is not None and not fut.done():
            fut.set_result(None)

    def _send_due(self, now: float) -> None:
        due = [(ch, streams.due_streams(ch.next_due, ch.interval_used, ch.rate_overrides,
                                        self.params, now)) for ch in list(self.channels)]
        if not any(d for _, d in due):
            return
        snap = self._snapshot()
        built: dict[int, list[Message]] = {}
        logged: set[int] = set()  # id() of the built messages already in the telemetry log
        for ch, ds in due:
            for stream in ds:
                if stream.msg_id not in built:
                    try:
                        built[stream.msg_id] = stream.build(snap)
                    except Exception:
                        built[stream.msg_id] = []
                        self._log_limited(f"build:{stream.msg_id}", "gcs_build_failed",
                                          msg_id=stream.msg_id, exc_info=True)
                for m in built[stream.msg_id]:
                    if ch.send_telemetry(m, log=id(m) not in logged):
                        logged.add(id(m))

    async def _housekeeping_loop(self) -> None:
        """Forget silent UDP peers; persist the signing timestamp every 30 s."""
        while True:
            await asyncio.sleep(HOUSEKEEPING_S)
            now = self._now()
            for ep in self.endpoints:
                ep.expire(now, self.udp_peer_timeout_s)
            try:
                self._update_home()
            except Exception:
                self._log_limited("home", "gcs_home_failed", exc_info=True)
            if now - self._last_persist_s >= SIGNING_PERSIST_S:
                self._last_persist_s = now
                self.signing.tick()  # the stream loop sleeps while no ground station is there
                self.signing.persist()
