"""Shared fixtures and the hypothesis profiles (bounded in `make test`, long in `make fuzz`)."""

from __future__ import annotations

import os
from pathlib import Path

from hypothesis import HealthCheck, settings

# Every test speaks MAVLink 2: pymavlink picks its protocol when mavutil is first imported,
# so this must be set before any test module imports it.
os.environ.setdefault("MAVLINK20", "1")

settings.register_profile(
    "ci", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "long", max_examples=20_000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parent.parent


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now (for a daemon's ground-station link)."""
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port: int = s.getsockname()[1]
    s.close()
    return port
