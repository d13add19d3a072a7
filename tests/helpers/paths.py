"""Where things are: the repository, the venv's console scripts; a free loopback UDP port."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
"""The directory of this interpreter's console scripts (`autopilot`, `sitl`)."""


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now (for a daemon's ground-station link)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
