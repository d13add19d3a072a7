"""MAVLink 2 message signing: the key file, the timestamp, and which unsigned messages pass.

pymavlink's generated `MAVLink` class does the signature arithmetic (`MAVLinkSigning`). This
module adds what the signing spec asks of a vehicle around it:

- the 32-byte secret key comes from a file (32 raw bytes or 64 hex digits); it is never
  logged, never a parameter, and never written to a telemetry log;
- the outgoing timestamp (10 µs units since 2015-01-01 UTC) is never behind the wall clock
  nor behind the last persisted value, so a reboot with a wrong clock cannot make the
  vehicle replay old timestamps;
- the replay table (each incoming stream's newest timestamp) is persisted with it, so a
  restart opens no replay window: pymavlink accepts a stream it does not know if it is at
  most a minute old, and a signed command recorded before the restart would otherwise be
  taken once more. The file is written before a signed message that acts is acted on
  (any but `NOT_PERSISTED_FIRST`: a command, a mode, a parameter...), at least once a second while
  signed traffic arrives, and at shutdown; a read-only or high-rate message (HEARTBEAT,
  MANUAL_CONTROL, a target's position) recorded in that last second changes nothing after a
  restart, which starts disarmed in HOLD;
- one `MAVLinkSigning` is shared by every link, so a packet recorded on one link cannot be
  replayed on another: the stream table (link id, system id, component id) -> newest
  timestamp is global;
- a signature whose hash is wrong no longer advances that stream's timestamp (pymavlink
  updates it before checking the hash, which lets one forged packet with a far-future
  timestamp lock a ground station out): `SigningMAVLink.check_signature` undoes it;
- pymavlink is told to decode everything (`allow_unsigned_callback` returns True); the
  link then asks `Signing.accepts(msg)`, which lets only a short list of read-only messages
  through unsigned and refuses the rest (counted, logged without the key).
"""

from __future__ import annotations

import contextlib
import json
import stat
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path

import structlog

from autopilot.gcs import dialect as mavlink
from autopilot.params import atomic_write

log = structlog.get_logger(__name__)

SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01T00:00:00Z
TICKS_PER_S = 100_000  # the signing timestamp counts 10 µs
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S  # pymavlink's "at most one minute behind"

UNSIGNED_OK: frozenset[int] = frozenset({
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST,
    mavlink.MAVLINK_MSG_ID_MISSION_ACK,
})
"""Read-only messages accepted unsigned while signing is on. An unsigned HEARTBEAT lets a
ground station see telemetry but does not count as a ground-station heartbeat (failsafe,
active GCS); see autopilot/gcs/link.py."""

NOT_PERSISTED_FIRST: frozenset[int] = UNSIGNED_OK | frozenset({
    mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    mavlink.MAVLINK_MSG_ID_TIMESYNC,
})
"""Signed messages that do not wait for the replay table to be written (read-only, or sent at
a rate where a write each would be too many); every other signed message does."""
PERSIST_INTERVAL_S = 1.0
"""The replay table is written at least this often while signed traffic arrives."""
MAX_PERSISTED_STREAMS = 64
"""The newest streams kept in the file (a stream is a link id, system id and component id)."""

TARGET_IDS: frozenset[int] = frozenset({
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET,
})


class SigningKeyError(ValueError):
    """The key file cannot be used; the message names the file, never its contents."""


def wall_to_signing_ticks(wall_s: float) -> int:
    """The MAVLink signing timestamp for a Unix time in seconds."""
    return max(0, int((wall_s - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


def load_key(path: Path) -> bytes:
    """Read a 32-byte signing key: 32 raw bytes, or 64 hex digits (whitespace ignored)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: cannot read ({exc.strerror})") from None
    key: bytes | None = None
    if len(data) == 32:
        key = data
    else:
        with contextlib.suppress(UnicodeDecodeError, ValueError):
            text = "".join(data.decode("ascii").split())
            if len(text) == 64:
                key = bytes.fromhex(text)
    if key is None:
        raise SigningKeyError(
            f"signing key file {path}: expected 32 raw bytes or 64 hex digits "
            f"(got {len(data)} bytes)")
    with contextlib.suppress(OSError):
        if path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            log.warning("signing_key_file_permissive", path=str(path),
                        advice="chmod 600 the key file")
    return key


class SigningMAVLink(mavlink.MAVLink):
    """The generated MAVLink codec, with a failed signature leaving the stream table alone."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """Check an incoming signature; on failure restore the stream's previous timestamp."""
        stream = (msgbuf[-13], srcSystem, srcComponent)
        table = self.signing.stream_timestamps
        before = table.get(stream)
        ok = bool(super().check_signature(msgbuf, srcSystem, srcComponent))
        if not ok:
            if before is None:
                table.pop(stream, None)
            else:
                table[stream] = before
        return ok


class Signing:
    """The vehicle's signing state, shared by every link; inactive when no key is given."""

    def __init__(
        self,
        key_path: Path | None,
        wall_clock: Callable[[], float],
        timestamp_path: Path | None = None,
        link_id: int = 0,
        unsigned_ok: Iterable[int] = UNSIGNED_OK,
        unsigned_target_ok: bool = False,
    ) -> None:
        self._wall_clock = wall_clock
        self.state = mavlink.MAVLinkSigning()
        self.state.link_id = link_id
        self.state.allow_unsigned_callback = _decode_everything
        self.unsigned_ok = frozenset(unsigned_ok) | (TARGET_IDS if unsigned_target_ok
                                                      else frozenset())
        self.refused: Counter[str] = Counter()
        self.timestamp_path: Path | None = None
        self._persisted_streams: dict[tuple[int, int, int], int] = {}
        self._last_persist_s = -float("inf")
        self.persists = 0
        """Times the timestamp and replay table were written."""
        if key_path is None:
            return
        self.state.secret_key = load_key(key_path)
        self.state.sign_outgoing = True
        self.timestamp_path = Path(timestamp_path) if timestamp_path else Path(
            f"{key_path}.timestamp")
        persisted, streams = self._persisted()
        self.state.timestamp = max(persisted, wall_to_signing_ticks(wall_clock()))
        self.state.stream_timestamps.update(streams)
        self._persisted_streams = dict(streams)
        log.info("signing_enabled", key_file=str(key_path),
                 timestamp_file=str(self.timestamp_path))

    @property
    def enabled(self) -> bool:
        """True when a key is loaded: outgoing packets are signed, incoming ones checked."""
        return self.state.secret_key is not None

    @property
    def timestamp(self) -> int:
        """The next outgoing signing timestamp (10 µs since 2015-01-01)."""
        return int(self.state.timestamp)

    def attach(self, mav: mavlink.MAVLink) -> None:
        """Make a link's codec use the shared signing state."""
        mav.signing = self.state

    def tick(self) -> None:
        """Bring the outgoing timestamp up to the wall clock (it never goes back)."""
        if self.enabled:
            self.state.timestamp = max(self.state.timestamp,
                                       wall_to_signing_ticks(self._wall_clock()))

    def accepts(self, msg: mavlink.MAVLink_message) -> tuple[bool, str]:
        """Whether a decoded message may be acted on; the reason if not (and it is counted).

        A signed message that acts has its stream's timestamp written first (see above).
        """
        if not self.enabled:
            return True, ""
        if getattr(msg, "_signed", False):
            self._persist_if_due(msg.get_msgId() not in NOT_PERSISTED_FIRST)
            return True, ""
        if msg.get_msgId() in self.unsigned_ok:
            return True, ""
        header = msg.get_header()
        flagged = bool(header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)
        reason = "bad signature or replayed timestamp" if flagged else "unsigned"
        self.refused[reason] += 1
        return False, reason

    def is_authenticated(self, msg: mavlink.MAVLink_message) -> bool:
        """True if signing is off or `msg` carried a valid signature."""
        return not self.enabled or bool(getattr(msg, "_signed", False))

    def _persist_if_due(self, acting: bool) -> None:
        """Write now if the message acts and its stream moved, or a second has passed."""
        table = self.state.stream_timestamps
        moved = any(self._persisted_streams.get(k) != v for k, v in table.items())
        if not moved:
            return
        if acting or self._wall_clock() - self._last_persist_s >= PERSIST_INTERVAL_S:
            self.persist()

    def persist(self) -> None:
        """Write the timestamp and the replay table to the file atomically (no key: no-op).

        JSON: ``{"timestamp": T, "streams": [[link_id, sysid, compid, T], ...]}``; a file
        holding only the integer (older versions) is read too.
        """
        if not self.enabled or self.timestamp_path is None:
            return
        self.tick()
        newest = sorted(self.state.stream_timestamps.items(), key=lambda kv: kv[1],
                        reverse=True)[:MAX_PERSISTED_STREAMS]
        text = json.dumps({"timestamp": self.timestamp,
                           "streams": [[*k, int(v)] for k, v in newest]}) + "\n"
        self._last_persist_s = self._wall_clock()
        try:
            atomic_write(self.timestamp_path, text.encode())
        except OSError as exc:
            log.error("signing_timestamp_save_failed", path=str(self.timestamp_path),
                      error=str(exc))
            return
        self._persisted_streams = dict(self.state.stream_timestamps)
        self.persists += 1

    def _persisted(self) -> tuple[int, dict[tuple[int, int, int], int]]:
        """The timestamp and replay table saved by the last run, or (0, {})."""
        assert self.timestamp_path is not None
        try:
            raw = json.loads(self.timestamp_path.read_text())
            if isinstance(raw, int) and not isinstance(raw, bool):
                return max(0, raw), {}
            streams: dict[tuple[int, int, int], int] = {}
            for entry in raw["streams"]:
                link_id, sysid, compid, ts = (int(x) for x in entry)
                streams[(link_id, sysid, compid)] = max(0, ts)
            return max(0, int(raw["timestamp"])), streams
        except FileNotFoundError:
            return 0, {}
        except (OSError, ValueError, TypeError, KeyError) as exc:
            log.warning("signing_timestamp_unreadable", path=str(self.timestamp_path),
                        error=str(exc))
            return 0, {}


def _decode_everything(mav: mavlink.MAVLink, msg_id: int) -> bool:
    """pymavlink hook: decode every packet; `Signing.accepts` decides what may act."""
    return True
