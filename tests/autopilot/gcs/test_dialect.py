"""The project dialect is mavgen's output for the standard XML and has what QGC needs."""

from __future__ import annotations

from pathlib import Path

from autopilot.gcs import dialect as mavlink
from autopilot.gcs.dialect_gen import OUTPUT, generate


def test_committed_dialect_is_exactly_mavgens_output(tmp_path: Path) -> None:
    """Regenerating from message_definitions/common.xml gives the committed file, byte for byte."""
    fresh = generate(tmp_path / "dialect.py")
    assert fresh.read_bytes() == OUTPUT.read_bytes()


def test_dialect_encodes_protocol_version_and_the_standard_modes() -> None:
    """PROTOCOL_VERSION (300), AVAILABLE_MODES (435), CURRENT_MODE (436) round-trip in MAVLink 2."""
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for msg in (
        mavlink.MAVLink_protocol_version_message(200, 100, 200, [1] * 8, [0] * 8),
        mavlink.MAVLink_available_modes_message(3, 2, 0, 4, 0, b"HOLD"),
        mavlink.MAVLink_current_mode_message(0, 4, 4),
    ):
        packet = msg.pack(codec)
        assert packet[0] == mavlink.PROTOCOL_MARKER_V2
        (back,) = mavlink.MAVLink(None).parse_buffer(packet)
        assert back.get_msgId() == msg.get_msgId() and back.to_dict() == msg.to_dict()
