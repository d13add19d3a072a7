"""Stream framing shared by the line-oriented codecs: NMEA 0183 sentences and UBX frames.

A `StreamDecoder` takes arbitrary chunks of bytes, keeps partial frames between chunks,
cuts out complete frames, hands each to a handler, and counts what it drops. It never
raises on bad input: a receiver that spews noise must not take the daemon down.

Framing rules (the decoding itself belongs to pynmea2 / pyais / pyubx2):

- NMEA / AIS: ``$`` or ``!``, then printable ASCII (no ``$``/``!``), ended by CR or LF.
  A start character or a non-printable byte inside a sentence means it was truncated.
- UBX (when enabled): ``B5 62``, a known class byte, id, u16 LE length, payload, 2-byte
  Fletcher checksum checked with ``pyubx2.isvalid_checksum``. On a bad checksum only the
  sync is skipped, so real frames hidden inside a false one are still found.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

import pynmea2
from pyubx2 import isvalid_checksum

from drivers.errors import (
    ChecksumError,
    DecodeError,
    InvalidValueError,
    UnsupportedMessageError,
)

M = TypeVar("M")

MAX_LINE = 256
"""Longest NMEA sentence accepted, in bytes (the standard says 82; receivers exceed it)."""
MAX_UBX_PAYLOAD = 4096
"""Longest UBX payload accepted; a header claiming more is treated as a false sync."""
# UBX classes u-blox defines (NAV, RXM, INF, ACK, CFG, UPD, MON, AID, TIM, ESF, MGA, LOG,
# SEC, HNR, NAV2): a sync pair followed by any other byte is not a frame.
_UBX_CLASSES = frozenset({0x01, 0x02, 0x04, 0x05, 0x06, 0x09, 0x0A, 0x0B, 0x0D, 0x10, 0x13,
                          0x21, 0x27, 0x28, 0x29})

_START_NMEA = re.compile(rb"[$!]")
_START_ANY = re.compile(rb"[$!]|\xb5\x62")
_BODY = re.compile(rb"[\x20\x22\x23\x25-\x7e]*")  # printable ASCII except '!' and '$'
_WHITESPACE = re.compile(rb"[\r\n]*")
# The usual case in one match: line ends, then straight away a whole sentence and its CR/LF.
# _split's general loop gives the same frame for it (no garbage before the start character,
# a body that ends in CR/LF); anything else falls through to that loop.
_WHOLE_LINE = re.compile(rb"[\r\n]*([$!][\x20\x22\x23\x25-\x7e]*)[\r\n]")

LineHandler = Callable[[str, float], list[M]]
FrameHandler = Callable[[bytes, float], list[M]]


class DecoderCounters:
    """Counts of what a decoder accepted and dropped, for telemetry and tests."""

    def __init__(self) -> None:
        """Start every count at zero."""
        self.frames_ok = 0
        """Frames that decoded cleanly (whether or not they produced a message)."""
        self.bad_frames = 0
        """Truncated, overlong or malformed frames."""
        self.bad_checksum = 0
        """Complete frames whose checksum/CRC did not match."""
        self.bad_values = 0
        """Frames that decoded but carried a physically absurd value."""
        self.unsupported = 0
        """Well-formed frames of a type this decoder does not turn into data."""
        self.garbage_bytes = 0
        """Bytes outside any frame (line noise, a sentence cut at connect time)."""

    def counters(self) -> dict[str, int]:
        """Return all counts by name."""
        return {
            "frames_ok": self.frames_ok,
            "bad_frames": self.bad_frames,
            "bad_checksum": self.bad_checksum,
            "bad_values": self.bad_values,
            "unsupported": self.unsupported,
            "garbage_bytes": self.garbage_bytes,
        }

    def _run(self, handler: Callable[..., list[M]], *args: object) -> list[M]:
        """Call a frame handler, turning any exception into the right count."""
        try:
            messages = handler(*args)
        except ChecksumError:
            self.bad_checksum += 1
            return []
        except InvalidValueError:
            self.bad_values += 1
            return []
        except UnsupportedMessageError:
            self.unsupported += 1
            return []
        except Exception:
            # Libraries raise all sorts (ValueError, IndexError, TypeError) on odd input;
            # a decoder must never raise on bytes from the wire, so every failure is counted.
            self.bad_frames += 1
            return []
        self.frames_ok += 1
        return messages


class StreamDecoder(DecoderCounters, Generic[M]):
    """Cuts NMEA sentences (and optionally UBX frames) out of a byte stream and decodes them."""

    def __init__(
        self,
        line_handler: LineHandler[M] | None,
        ubx_handler: FrameHandler[M] | None = None,
    ) -> None:
        """Decode sentences with ``line_handler`` and, if given, UBX frames with ``ubx_handler``."""
        super().__init__()
        self._line_handler = line_handler
        self._ubx_handler = ubx_handler
        self._start = _START_ANY if ubx_handler is not None else _START_NMEA
        self._buf = bytearray()

    def feed(self, data: bytes, t: float) -> list[M]:
        """Add received bytes (received at loop time ``t``); return the messages completed."""
        self._buf += data
        out: list[M] = []
        for kind, frame in self._split():
            handler = self._decode_line if kind == "line" else self._decode_ubx
            out.extend(self._run(handler, frame, t))
        return out

    def _decode_line(self, frame: bytes, t: float) -> list[M]:
        """Decode one sentence (without CR/LF)."""
        if self._line_handler is None:
            raise UnsupportedMessageError("NMEA sentences not decoded on this stream")
        return self._line_handler(frame.decode("ascii"), t)

    def _decode_ubx(self, frame: bytes, t: float) -> list[M]:
        """Decode one checksum-verified UBX frame."""
        assert self._ubx_handler is not None
        return self._ubx_handler(frame, t)

    def _split(self) -> list[tuple[str, bytes]]:
        """Cut complete frames from the buffer, count what is dropped, keep any partial frame."""
        buf = self._buf
        n = len(buf)
        i = 0
        frames: list[tuple[str, bytes]] = []
        while i < n:
            line = _WHOLE_LINE.match(buf, i)
            if line is not None and line.end(1) - line.start(1) <= MAX_LINE:
                frames.append(("line", line[1]))
                i = line.end()
                continue
            i = _WHITESPACE.match(buf, i).end()  # type: ignore[union-attr]  # always matches
            match = self._start.search(buf, i)
            if match is None:
                # Keep a trailing 0xB5: it may be the first half of a UBX sync.
                keep = 1 if self._ubx_handler is not None and buf[n - 1] == 0xB5 else 0
                self.garbage_bytes += max(n - i - keep, 0)
                i = max(n - keep, i)
                break
            self.garbage_bytes += match.start() - i
            s = match.start()
            if buf[s] in b"$!":
                end = _BODY.match(buf, s + 1).end()  # type: ignore[union-attr]
                if end - s > MAX_LINE:
                    self.bad_frames += 1
                    i = end
                elif end == n:
                    i = s
                    break  # incomplete: wait for more bytes
                elif buf[end] in b"\r\n":
                    frames.append(("line", bytes(buf[s:end])))
                    i = end
                else:
                    self.bad_frames += 1  # cut short by a new start or a binary byte
                    i = end
                continue
            # UBX
            if n - s < 6:
                i = s
                break
            if buf[s + 2] not in _UBX_CLASSES:
                self.garbage_bytes += 2
                i = s + 2
                continue
            length = buf[s + 4] | (buf[s + 5] << 8)
            if length > MAX_UBX_PAYLOAD:
                self.bad_frames += 1
                i = s + 2
                continue
            total = length + 8
            if n - s < total:
                i = s
                break
            frame = bytes(buf[s : s + total])
            if not isvalid_checksum(frame):
                self.bad_checksum += 1
                i = s + 2
                continue
            frames.append(("ubx", frame))
            i = s + total
        del buf[:i]
        return frames


_HEX = frozenset("0123456789ABCDEFabcdef")


def nmea_checksum(body: bytes) -> int:
    """NMEA 0183's checksum: the XOR of every byte between the start character and '*'
    (as pynmea2's, over bytes rather than characters).

    The bytes as one integer, folded in halves until one byte is left: XOR is taken
    bitwise, so the high half XORed onto the low half keeps the XOR of all bytes. ~1.1 µs
    for an 80-byte sentence against ~1.9 µs byte by byte (``functools.reduce``), which
    tests/drivers/test_nmea.py holds it equal to."""
    x = int.from_bytes(body, "little")
    n = len(body)
    while n > 1:
        half = (n + 1) // 2
        x = (x >> (8 * half)) ^ (x & ((1 << (8 * half)) - 1))
        n = half
    return x


def parse_nmea(line: str) -> pynmea2.NMEASentence:
    """Parse one checksummed NMEA sentence with pynmea2, mapping its errors to ours.

    The usual form, ``$...*hh`` with one '*' and a checksum that matches, is parsed by
    pynmea2 without the checksum it has just been checked against; every other line goes to
    pynmea2 whole, so a sentence is refused for what pynmea2 finds wrong first.
    """
    if "*" not in line:
        raise DecodeError(f"no checksum: {line!r}")
    star = len(line) - 3
    try:
        if (star > 0 and line[0] == "$" and line.find("*") == star
                and line[star + 1] in _HEX and line[star + 2] in _HEX
                and int(line[star + 1:], 16) == nmea_checksum(line[1:star].encode("ascii"))):
            return pynmea2.parse(line[:star])
        return pynmea2.parse(line, check=True)
    except pynmea2.ChecksumError as exc:
        raise ChecksumError(str(exc)) from exc
    except pynmea2.SentenceTypeError as exc:
        raise UnsupportedMessageError(str(exc)) from exc
    except pynmea2.ParseError as exc:
        raise DecodeError(str(exc)) from exc


def as_float(value: object, name: str) -> float:
    """Convert a pynmea2 field (float, Decimal, int or str) to a finite float."""
    try:
        result = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise DecodeError(f"{name}={value!r} is not a number") from exc
    if not math.isfinite(result):
        raise InvalidValueError(f"{name}={value!r} is not finite")
    return result


def as_int(value: object, name: str) -> int:
    """Convert a pynmea2 field (int or decimal str) to an int."""
    if isinstance(value, int):
        return value
    if isinstance(value, str) and value.strip().isdigit():
        return int(value)
    raise DecodeError(f"{name}={value!r} is not an integer")


def render_nmea(sentence: pynmea2.NMEASentence) -> bytes:
    """Render a pynmea2 sentence as checksummed ``$...*hh\\r\\n`` bytes (pynmea2's
    ``render(checksum=True, dollar=True, newline=True)``, its checksum by `nmea_checksum`)."""
    body = sentence.render(checksum=False, dollar=False).encode("ascii")
    return b"$%s*%02X\r\n" % (body, nmea_checksum(body))


def render_talker_sentence(talker: str, sentence_type: str, fields: Sequence[str]) -> bytes:
    """`render_nmea` of ``pynmea2.TalkerSentence(talker, sentence_type, fields)``, without
    making the sentence object: its render is the identifier ``TTsss,`` and the fields
    joined by commas. The simulated receivers and radar send tens of thousands a run."""
    body = f"{talker}{sentence_type},{','.join(fields)}".encode("ascii")
    return b"$%s*%02X\r\n" % (body, nmea_checksum(body))
