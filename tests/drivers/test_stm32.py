"""STM32 board protocol: the worked examples of docs/stm32-protocol.md, CRC, corruption, fuzz.

The example frames below are duplicated from docs/stm32-protocol.md §6 (and a test checks
that the document still shows exactly these bytes), so the firmware engineers' reference
and the host implementation cannot drift apart.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from cobs import cobs
from hypothesis import given
from hypothesis import strategies as st

from drivers.messages import (
    ActuatorFault,
    ActuatorFeedback,
    ActuatorSetpoint,
    BoardHeartbeat,
    BoardNode,
)
from drivers.stm32 import (
    MAX_ENCODED_FRAME,
    PROTOCOL_VERSION,
    Stm32Decoder,
    Stm32Encoder,
    crc16,
    encode_feedback,
    encode_frame,
    encode_heartbeat,
    encode_message,
    encode_setpoint,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "stm32-protocol.md"

# (doc section, wire hex, the message it carries, its seq) — docs/stm32-protocol.md §6.
EXAMPLES = [
    ("6.1", "0a 01 07 e2 04 18 fc 01 df 98 00",
     ActuatorSetpoint(0.0, 12.5, math.radians(-10.0), True, seq=7), 7),
    ("6.2", "03 01 08 01 01 01 01 03 ed 44 00",
     ActuatorSetpoint(0.0, 0.0, 0.0, False, seq=8), 8),
    ("6.3", "09 02 2a d2 04 25 fc 38 31 01 05 01 07 0b e3 00",
     ActuatorFeedback(0.0, 12.34, math.radians(-9.87), 12.6, ActuatorFault(0), armed=True,
                      setpoint_seq=7), 42),
    ("6.4", "03 02 2b 01 01 01 04 04 29 08 05 02 08 dd 36 00",
     ActuatorFeedback(0.0, 0.0, 0.0, 10.5, ActuatorFault.UNDERVOLTAGE, watchdog_tripped=True,
                      setpoint_seq=8), 43),
    ("6.5", "02 03 02 01 03 e8 03 01 03 92 e4 00",
     BoardHeartbeat(0.0, BoardNode.HOST, 1.0, PROTOCOL_VERSION), 0),
    ("6.6", "08 03 c8 01 01 c0 d0 38 03 0e a9 00",
     BoardHeartbeat(0.0, BoardNode.BOARD, 3723.456, PROTOCOL_VERSION), 200),
]


def crc16_bitwise(data: bytes) -> int:
    """The doc's bitwise C reference CRC, transcribed, as an independent oracle."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def _same(a: object, b: object) -> None:
    """Assert two messages are equal, comparing floats to the wire's resolution."""
    assert type(a) is type(b)
    for name in a.__dataclass_fields__:  # type: ignore[attr-defined]
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float):
            assert x == pytest.approx(y, abs=1e-4), name
        else:
            assert x == y, name


def test_crc_check_value() -> None:
    """CRC-16/CCITT-FALSE of '123456789' is 0x29B1, and matches the bitwise reference."""
    assert crc16(b"123456789") == 0x29B1
    assert crc16_bitwise(b"123456789") == 0x29B1


@given(st.binary(max_size=64))
def test_property_crc_matches_bitwise_reference(data: bytes) -> None:
    """binascii.crc_hqx(data, 0xFFFF) equals the documented bitwise algorithm for any data."""
    assert crc16(data) == crc16_bitwise(data)


@pytest.mark.parametrize(("section", "wire", "message", "seq"), EXAMPLES)
def test_documented_examples_decode(section: str, wire: str, message: object, seq: int) -> None:
    """Each worked example's wire bytes decode to the message the document describes."""
    decoder = Stm32Decoder()
    (decoded,) = decoder.feed(bytes.fromhex(wire), 0.0)
    _same(decoded, message)
    assert decoder.counters()["frames_ok"] == 1


@pytest.mark.parametrize(("section", "wire", "message", "seq"), EXAMPLES)
def test_documented_examples_encode(section: str, wire: str, message: object, seq: int) -> None:
    """Encoding each example's message gives exactly the documented wire bytes."""
    assert encode_message(message, seq).hex(" ") == wire  # type: ignore[arg-type]


def test_document_shows_these_examples() -> None:
    """docs/stm32-protocol.md still contains every example's wire bytes in its section."""
    text = DOC.read_text()
    shown = re.findall(r"^wire: ([0-9a-f ]+)$", text, flags=re.MULTILINE)
    assert shown == [wire for _, wire, _, _ in EXAMPLES]
    for section, _, _, _ in EXAMPLES:
        assert f"### {section} " in text
    assert "0x29B1" in text and "0x1021" in text and "0xFFFF" in text


def test_examples_crc_and_cobs_by_hand() -> None:
    """The first example's CRC and COBS bytes check out without the codec."""
    body = bytes.fromhex("01 07 e2 04 18 fc 01")
    assert crc16_bitwise(body) == 0x98DF
    assert cobs.encode(body + bytes.fromhex("df 98")) + b"\x00" == bytes.fromhex(EXAMPLES[0][1])


def test_stream_of_frames_in_chunks_and_seq_gaps() -> None:
    """Frames split across reads decode in order; a missing seq is counted as a gap."""
    enc = Stm32Encoder()
    setpoints = [ActuatorSetpoint(0.0, 1.0 * i, 0.01 * i, True) for i in range(5)]
    frames = [enc.setpoint(sp) for sp in setpoints]
    data = b"".join(frames[:2] + frames[3:])  # seq 2 lost
    decoder = Stm32Decoder()
    out = [m for i in range(0, len(data), 3) for m in decoder.feed(data[i : i + 3], 1.0)]
    assert [m.seq for m in out] == [0, 1, 3, 4]  # type: ignore[union-attr]
    assert decoder.seq_gaps == 1
    assert enc.setpoint_seq == 5


def test_corrupt_frames_are_dropped_and_counted() -> None:
    """Bit flips, truncation, unknown ids and short payloads never produce a message."""
    good = encode_setpoint(ActuatorSetpoint(0.0, 10.0, 0.1, True), 1)
    flipped = bytearray(good)
    flipped[4] ^= 0x10
    truncated = good[:5] + b"\x00"
    unknown = encode_frame(0x7F, 0, b"\x01\x02")
    short = encode_frame(0x01, 0, b"\x01\x02")
    bad_cobs = b"\x09\x01\x02\x00"  # code byte runs past the frame end
    decoder = Stm32Decoder()
    out = decoder.feed(bytes(flipped) + truncated + unknown + short + bad_cobs + good, 2.0)
    assert len(out) == 1 and isinstance(out[0], ActuatorSetpoint)
    assert decoder.bad_checksum == 1  # the flip
    assert decoder.unsupported == 1  # the unknown msg_id
    assert decoder.bad_frames == 3  # truncated (COBS runs out), short payload, bad COBS


def test_longer_payload_is_accepted_for_forward_compatibility() -> None:
    """A payload with extra trailing bytes (a newer protocol) decodes its known fields."""
    frame = encode_setpoint(ActuatorSetpoint(0.0, 3.0, 0.0, True), 9)
    body = cobs.decode(frame[:-1])[:-2] + b"\xaa\xbb"
    extended = encode_frame(body[0], body[1], body[2:])
    (msg,) = Stm32Decoder().feed(extended, 0.0)
    assert isinstance(msg, ActuatorSetpoint) and msg.n_rps == 3.0


def test_absurd_values_are_counted_not_emitted() -> None:
    """A valid frame commanding a 120° rudder is a bad value, never a setpoint."""
    frame = encode_frame(0x01, 0, (1000).to_bytes(2, "little", signed=True)
                         + (12000).to_bytes(2, "little", signed=True) + b"\x01")
    decoder = Stm32Decoder()
    assert decoder.feed(frame, 0.0) == [] and decoder.bad_values == 1


def test_noise_without_delimiter_is_discarded() -> None:
    """A long run of bytes without 0x00 is dropped as one bad frame, then decoding resumes."""
    decoder = Stm32Decoder()
    good = encode_heartbeat(BoardHeartbeat(0.0, BoardNode.BOARD, 5.0, 1), 3)
    assert decoder.feed(b"\x55" * (MAX_ENCODED_FRAME + 10), 0.0) == []
    assert decoder.feed(b"\x55" * 20 + b"\x00" + good, 0.0) != []
    assert decoder.bad_frames == 1
    assert decoder.feed(b"\x00\x00" + good, 0.0) != []  # empty frames are ignored


def test_feedback_flags_round_trip() -> None:
    """Status bits and fault bits survive encode → decode, unknown fault bits included."""
    fb = ActuatorFeedback(0.0, -5.5, math.radians(30), 24.0,
                          ActuatorFault.ESTOP | ActuatorFault(0x8000), armed=False,
                          watchdog_tripped=True, setpoint_seq=255)
    (decoded,) = Stm32Decoder().feed(encode_feedback(fb, 0), 0.0)
    _same(decoded, fb)
    assert ActuatorFault.ESTOP in decoded.faults  # type: ignore[union-attr]


@given(
    n=st.floats(-300, 300),
    rudder=st.floats(-math.pi / 2, math.pi / 2),
    armed=st.booleans(),
    seq=st.integers(0, 255),
)
def test_property_setpoint_round_trip(n: float, rudder: float, armed: bool, seq: int) -> None:
    """Any valid setpoint survives encode → decode to 0.01 rev/s and 0.01°."""
    (msg,) = Stm32Decoder().feed(encode_setpoint(ActuatorSetpoint(0.0, n, rudder, armed), seq),
                                 4.0)
    assert isinstance(msg, ActuatorSetpoint)
    assert msg.n_rps == pytest.approx(n, abs=0.0051)  # half an LSB
    assert math.degrees(msg.rudder_rad) == pytest.approx(math.degrees(rudder), abs=0.0051)
    assert (msg.armed, msg.seq, msg.t) == (armed, seq, 4.0)


@given(st.binary(max_size=300), st.integers(1, 40))
def test_property_fuzz_random_bytes_never_raise(data: bytes, chunk: int) -> None:
    """Random bytes never raise and never yield a message with absurd values."""
    decoder = Stm32Decoder()
    for i in range(0, len(data), chunk):
        for msg in decoder.feed(data[i : i + chunk], 0.0):
            if isinstance(msg, ActuatorSetpoint | ActuatorFeedback):
                assert abs(msg.rudder_rad) <= math.pi / 2 and abs(msg.n_rps) <= 300


def test_fuzz_every_single_byte_corruption_is_rejected() -> None:
    """Changing any one byte of a documented frame, to any value, never yields a message."""
    for _, wire, _, _ in EXAMPLES:
        good = bytes.fromhex(wire)
        for at in range(len(good) - 1):  # every byte but the delimiter
            for value in range(256):
                if value == good[at]:
                    continue
                corrupt = bytearray(good)
                corrupt[at] = value
                decoder = Stm32Decoder()
                assert decoder.feed(bytes(corrupt), 0.0) == [], (wire, at, value)
