"""Telemetry log: every MAVLink packet in and out, in the `.tlog` format MAVProxy writes.

Each record is an 8-byte big-endian Unix timestamp in microseconds followed by the raw
packet, exactly as `mavutil.mavlink_connection("x.tlog")` and mavlogdump.py read it. The
timestamp is wall-clock time by that format's definition, taken from an injected callable
so a virtual-time run stamps virtual time. SETUP_SIGNING carries the secret key, so it is
never written, whichever way it travels.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from pymavlink.dialects.v20 import development as mavlink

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
    """Append timestamped raw packets to a `.tlog` file, flushed after each packet."""

    def __init__(self, path: Path, wall_clock: Callable[[], float]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._wall_clock = wall_clock
        self._file: BinaryIO | None = open(self.path, "ab")  # noqa: SIM115 - closed in close()
        self.packets = 0

    def write(self, packet: bytes) -> None:
        """Record one packet (in or out) stamped now; SETUP_SIGNING and non-packets dropped."""
        if self._file is None:
            return
        msg_id = packet_msg_id(packet)
        if msg_id is None or msg_id in NEVER_LOGGED:
            return
        stamp_us = max(0, int(self._wall_clock() * 1_000_000))
        self._file.write(_STAMP.pack(stamp_us) + bytes(packet))
        self._file.flush()
        self.packets += 1

    def close(self) -> None:
        """Flush and close the file; later writes are ignored."""
        if self._file is not None:
            self._file.flush()
            self._file.close()
            self._file = None

    def __enter__(self) -> TlogWriter:
        """Context-manager entry: the writer itself."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Context-manager exit: close."""
        self.close()
