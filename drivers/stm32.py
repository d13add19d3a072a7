"""The STM32 actuator board protocol: COBS frames with CRC-16/CCITT-FALSE, both directions.

The full specification, for firmware engineers, is ``docs/stm32-protocol.md``; this module
is its reference implementation, used by the daemon (host side) and by the SITL board
emulator (board side). In short:

- wire frame = ``COBS(body) 00``; body = ``msg_id u8 | seq u8 | payload | crc u16 LE``,
  CRC-16/CCITT-FALSE (``binascii.crc_hqx(data, 0xFFFF)``) over msg_id, seq and payload.
- SETPOINT (0x01, host → board, ≥ 10 Hz): n int16 0.01 rev/s, rudder int16 0.01°, flags u8.
- FEEDBACK (0x02, board → host, 10 Hz): n, rudder, supply u16 mV, faults u16, status u8,
  last setpoint seq u8.
- HEARTBEAT (0x03, both ways, 1 Hz): protocol version u8, node u8, uptime u32 ms.

The propeller speed is an integer (0.01 rev/s) rather than a float32 so the board never has
to reject NaN/inf, the resolution is explicit, and the layout is the same on every MCU.
Corrupt frames (COBS error, CRC mismatch, short payload, unknown id) are counted and
dropped, never acted on. A payload longer than its layout is accepted and the extra bytes
ignored (later protocol versions append fields).
"""

from __future__ import annotations

import binascii
import math
import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag

from cobs import cobs

from drivers.errors import ChecksumError, DecodeError, UnsupportedMessageError
from drivers.framing import DecoderCounters
from drivers.messages import (
    ActuatorFault,
    ActuatorFeedback,
    ActuatorSetpoint,
    BoardHeartbeat,
    BoardNode,
    Stm32Message,
)

PROTOCOL_VERSION = 1
WATCHDOG_TIMEOUT_S = 0.5
"""The board goes safe when no valid SETPOINT has arrived for this long."""
SETPOINT_RATE_MIN_HZ = 10.0
FEEDBACK_RATE_HZ = 10.0
HEARTBEAT_RATE_HZ = 1.0
MAX_ENCODED_FRAME = 64
"""Longest COBS-encoded frame accepted (without the delimiter); longer runs are noise."""


class MsgId(IntEnum):
    """Message identifiers (first body byte)."""

    SETPOINT = 0x01
    FEEDBACK = 0x02
    HEARTBEAT = 0x03


class SetpointFlags(IntFlag):
    """SETPOINT ``flags`` bits (bits 1-7 reserved, sent 0)."""

    ARMED = 1 << 0


class StatusFlags(IntFlag):
    """FEEDBACK ``status`` bits (bits 2-7 reserved, sent 0)."""

    ARMED = 1 << 0
    WATCHDOG = 1 << 1


HEADER = struct.Struct("<BB")
CRC = struct.Struct("<H")
SETPOINT = struct.Struct("<hhB")
FEEDBACK = struct.Struct("<hhHHBB")
HEARTBEAT = struct.Struct("<BBI")
_LAYOUTS = {MsgId.SETPOINT: SETPOINT, MsgId.FEEDBACK: FEEDBACK, MsgId.HEARTBEAT: HEARTBEAT}
_LAYOUT_OF_ID = {int(k): v for k, v in _LAYOUTS.items()}  # by the plain byte: no enum lookup
_SP_ARMED = int(SetpointFlags.ARMED)
_ST_ARMED = int(StatusFlags.ARMED)
_ST_WATCHDOG = int(StatusFlags.WATCHDOG)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_frame(msg_id: int, seq: int, payload: bytes) -> bytes:
    """Frame a payload: header and CRC, COBS-encoded, followed by the 0x00 delimiter."""
    body = HEADER.pack(msg_id, seq & 0xFF) + payload
    return cobs.encode(body + CRC.pack(crc16(body))) + b"\x00"


def _centi(value: float, name: str) -> int:
    """Round to hundredths as an int16, refusing values that do not fit."""
    raw = round(value * 100.0)
    if not -32768 <= raw <= 32767:
        raise ValueError(f"{name}={value} does not fit int16 hundredths")
    return raw


def encode_setpoint(sp: ActuatorSetpoint, seq: int) -> bytes:
    """Encode a SETPOINT frame (host → board)."""
    flags = _SP_ARMED if sp.armed else 0
    payload = SETPOINT.pack(
        _centi(sp.n_rps, "n_rps"), _centi(math.degrees(sp.rudder_rad), "rudder_deg"), flags
    )
    return encode_frame(MsgId.SETPOINT, seq, payload)


def encode_feedback(fb: ActuatorFeedback, seq: int) -> bytes:
    """Encode a FEEDBACK frame (board → host)."""
    status = (_ST_ARMED if fb.armed else 0) | (_ST_WATCHDOG if fb.watchdog_tripped else 0)
    payload = FEEDBACK.pack(
        _centi(fb.n_rps, "n_rps"),
        _centi(math.degrees(fb.rudder_rad), "rudder_deg"),
        round(fb.supply_v * 1000.0),
        int(fb.faults),
        status,
        fb.setpoint_seq,
    )
    return encode_frame(MsgId.FEEDBACK, seq, payload)


def encode_heartbeat(hb: BoardHeartbeat, seq: int) -> bytes:
    """Encode a HEARTBEAT frame (either direction)."""
    uptime_ms = min(round(hb.uptime_s * 1000.0), 0xFFFFFFFF)
    payload = HEARTBEAT.pack(hb.protocol_version, hb.node, uptime_ms)
    return encode_frame(MsgId.HEARTBEAT, seq, payload)


def encode_message(msg: Stm32Message, seq: int) -> bytes:
    """Encode any STM32 message by its type."""
    if isinstance(msg, ActuatorSetpoint):
        return encode_setpoint(msg, seq)
    if isinstance(msg, ActuatorFeedback):
        return encode_feedback(msg, seq)
    return encode_heartbeat(msg, seq)


@dataclass
class Stm32Encoder:
    """Encodes messages with a per-message-type sequence number that wraps at 256."""

    setpoint_seq: int = 0
    feedback_seq: int = 0
    heartbeat_seq: int = 0

    def setpoint(self, sp: ActuatorSetpoint) -> bytes:
        """Encode a SETPOINT with the next sequence number."""
        frame = encode_setpoint(sp, self.setpoint_seq)
        self.setpoint_seq = (self.setpoint_seq + 1) & 0xFF
        return frame

    def feedback(self, fb: ActuatorFeedback) -> bytes:
        """Encode a FEEDBACK with the next sequence number."""
        frame = encode_feedback(fb, self.feedback_seq)
        self.feedback_seq = (self.feedback_seq + 1) & 0xFF
        return frame

    def heartbeat(self, hb: BoardHeartbeat) -> bytes:
        """Encode a HEARTBEAT with the next sequence number."""
        frame = encode_heartbeat(hb, self.heartbeat_seq)
        self.heartbeat_seq = (self.heartbeat_seq + 1) & 0xFF
        return frame


def decode_body(body: bytes, t: float) -> tuple[int, Stm32Message]:
    """Decode one COBS-decoded frame body; return (seq, message) or raise `DecodeError`."""
    if len(body) < HEADER.size + CRC.size:
        raise DecodeError(f"frame of {len(body)} bytes is shorter than header + CRC")
    (received_crc,) = CRC.unpack_from(body, len(body) - CRC.size)
    if crc16(body[: -CRC.size]) != received_crc:
        raise ChecksumError("STM32 frame CRC mismatch")
    msg_id, seq = HEADER.unpack_from(body)
    payload = body[HEADER.size : -CRC.size]
    layout = _LAYOUT_OF_ID.get(msg_id)
    if layout is None:
        raise UnsupportedMessageError(f"unknown STM32 msg_id {msg_id:#04x}")
    if len(payload) < layout.size:
        raise DecodeError(f"msg_id {msg_id:#04x} payload {len(payload)} < {layout.size} bytes")
    fields = layout.unpack_from(payload)
    if msg_id == MsgId.SETPOINT:
        n_c, rudder_c, flags = fields
        return seq, ActuatorSetpoint(
            t=t,
            n_rps=n_c / 100.0,
            rudder_rad=math.radians(rudder_c / 100.0),
            armed=bool(flags & _SP_ARMED),
            seq=seq,
        )
    if msg_id == MsgId.FEEDBACK:
        n_c, rudder_c, supply_mv, faults, status, sp_seq = fields
        return seq, ActuatorFeedback(
            t=t,
            n_rps=n_c / 100.0,
            rudder_rad=math.radians(rudder_c / 100.0),
            supply_v=supply_mv / 1000.0,
            faults=ActuatorFault(faults),
            armed=bool(status & _ST_ARMED),
            watchdog_tripped=bool(status & _ST_WATCHDOG),
            setpoint_seq=sp_seq,
        )
    version, node, uptime_ms = fields
    try:
        board_node = BoardNode(node)
    except ValueError as exc:
        raise DecodeError(f"HEARTBEAT node {node} is not host (0) or board (1)") from exc
    return seq, BoardHeartbeat(
        t=t, node=board_node, uptime_s=uptime_ms / 1000.0, protocol_version=version
    )


class Stm32Decoder(DecoderCounters):
    """Stateful decoder of the STM32 link's byte stream (either direction)."""

    def __init__(self) -> None:
        """Start with an empty buffer and zero counts."""
        super().__init__()
        self.seq_gaps = 0
        """Frames missing according to sequence numbers (per message type)."""
        self._last_seq: dict[int, int] = {}
        self._buf = bytearray()
        self._discarding = False

    def counters(self) -> dict[str, int]:
        """Return all counts by name, including sequence gaps."""
        return {**super().counters(), "seq_gaps": self.seq_gaps}

    def feed(self, data: bytes, t: float) -> list[Stm32Message]:
        """Add received bytes (received at loop time ``t``); return the messages completed."""
        self._buf += data
        out: list[Stm32Message] = []
        while True:
            end = self._buf.find(0)
            if end < 0:
                if len(self._buf) > MAX_ENCODED_FRAME:
                    if not self._discarding:
                        self.bad_frames += 1
                    self.garbage_bytes += len(self._buf)
                    self._buf.clear()
                    self._discarding = True
                break
            encoded = bytes(self._buf[:end])
            del self._buf[: end + 1]
            if self._discarding:
                self.garbage_bytes += len(encoded)
                self._discarding = False
                continue
            if encoded:  # an empty frame (00 00) is a legal resync and carries nothing
                out.extend(self._run(self._decode, encoded, t))
        return out

    def _decode(self, encoded: bytes, t: float) -> list[Stm32Message]:
        """COBS-decode one frame, check it and build its message."""
        if len(encoded) > MAX_ENCODED_FRAME:
            raise DecodeError(f"frame of {len(encoded)} bytes is too long")
        try:
            body = cobs.decode(encoded)
        except cobs.DecodeError as exc:
            raise DecodeError(f"COBS: {exc}") from exc
        seq, msg = decode_body(body, t)
        msg_id = body[0]
        last = self._last_seq.get(msg_id)
        if last is not None:
            self.seq_gaps += (seq - last - 1) & 0xFF
        self._last_seq[msg_id] = seq
        return [msg]
