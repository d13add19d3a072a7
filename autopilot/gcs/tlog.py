"""Telemetry log: every MAVLink packet in and out, in the `.tlog` format MAVProxy writes.

Each record is an 8-byte big-endian Unix timestamp in microseconds followed by the raw
packet, exactly as `mavutil.mavlink_connection("x.tlog")` and mavlogdump.py read it. The
timestamp is wall-clock time by that format's definition, taken from an injected callable
so a virtual-time run stamps virtual time. SETUP_SIGNING carries the secret key, so it is
never written, whichever way it travels.

The log is capped and can never hurt the link: it rotates at `max_bytes` keeping `keep` old
files (`x.tlog.1` newest), so it holds at most (keep + 1) × max_bytes; inbound packets are
recorded within a byte budget (`inbound_bytes_per_s`, a token bucket), so a flood is counted
(`inbound_skipped`) rather than recorded; a write that fails (a full disk) is undone to the
last whole record, never raises, sets `problem` and tells `on_problem` once, and the file is
tried again every `retry_s`.
"""

from __future__ import annotations

import contextlib
import struct
import time
from collections.abc import Callable
from pathlib import Path

from autopilot.gcs import dialect as mavlink
from autopilot.logfile import CappedAppendFile

NEVER_LOGGED: frozenset[int] = frozenset({mavlink.MAVLINK_MSG_ID_SETUP_SIGNING})

_STAMP = struct.Struct(">Q")


def packet_msg_id(packet: bytes) -> int | None:
    """The message id in a raw MAVLink 1 or 2 packet header, or None if it is not one."""
    if len(packet) >= 10 and packet[0] == mavlink.PROTOCOL_MARKER_V2:
        return packet[7] | (packet[8] << 8) | (packet[9] << 16)
    if len(packet) >= 6 and packet[0] == mavlink.PROTOCOL_MARKER_V1:
        return packet[5]
    return None


class TlogWriter:
    """Append timestamped raw packets to a `.tlog` file, one write per record (see above)."""

    def __init__(self, path: Path, wall_clock: Callable[[], float], *,
                 max_bytes: int = 50 * 1024 * 1024, keep: int = 5,
                 inbound_bytes_per_s: float = 16 * 1024, retry_s: float = 30.0,
                 on_problem: Callable[[str], None] | None = None) -> None:
        self.path = Path(path)
        self._wall_clock = wall_clock
        self.inbound_bytes_per_s = float(inbound_bytes_per_s)
        self._tokens = 4.0 * self.inbound_bytes_per_s
        self._tokens_t: float | None = None
        self._on_problem = on_problem
        self._closed = False
        self.problem = ""
        self.packets = 0
        self.inbound_skipped = 0
        self.failed_writes = 0
        self._file = CappedAppendFile(self.path, max_bytes, max(0, int(keep)), retry_s=retry_s,
                                      clock=wall_clock, on_error=self._fail, make_parent=True)
        self._file.open()

    def _fail(self, exc: OSError) -> None:
        self.failed_writes += 1
        if not self.problem:
            self.problem = f"tlog {self.path.name}: {exc.strerror or exc}"
            if self._on_problem is not None:
                with contextlib.suppress(Exception):
                    self._on_problem(self.problem)

    def _inbound_allowed(self, n: int) -> bool:
        now = time.monotonic()  # a rate of real traffic, whatever clock stamps the records
        if self._tokens_t is not None:
            self._tokens = min(4.0 * self.inbound_bytes_per_s,
                               self._tokens + (now - self._tokens_t) * self.inbound_bytes_per_s)
        self._tokens_t = now
        if self._tokens < n:
            self.inbound_skipped += 1
            return False
        self._tokens -= n
        return True

    def write(self, packet: bytes, inbound: bool = False) -> None:
        """Record one packet stamped now; never raises (SETUP_SIGNING, non-packets dropped)."""
        if self._closed:
            return
        msg_id = packet_msg_id(packet)
        if msg_id is None or msg_id in NEVER_LOGGED:
            return
        if inbound and not self._inbound_allowed(len(packet) + _STAMP.size):
            return
        stamp_us = max(0, int(self._wall_clock() * 1_000_000))
        if not self._file.append(_STAMP.pack(stamp_us) + bytes(packet)):
            return
        self.packets += 1
        if self.problem:
            self.problem = ""  # written again: a later failure is a new episode

    def close(self) -> None:
        """Close the file; later writes are ignored."""
        self._closed = True
        self._file.close()

    def __enter__(self) -> TlogWriter:
        """Context-manager entry: the writer itself."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Context-manager exit: close."""
        self.close()
