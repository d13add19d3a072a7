"""A daemon with no devices (its serial ports absent) and a pymavlink ground station for it."""

from __future__ import annotations

import time
from pathlib import Path


def _config(tmp: Path, port: int) -> Path:
    path = tmp / "config.toml"
    path.write_text(f"""
[gnss.bow]
url = "serial:{tmp}/no-such-bow"
[gnss.stern]
url = "serial:{tmp}/no-such-stern"
[actuators]
url = "serial:{tmp}/no-such-board"
[target]
url = "udpin:127.0.0.1:0"
[gcs]
endpoints = ["udpin:127.0.0.1:{port}"]
[logging]
dir = "{tmp}/logs"
""")
    return path


def _gcs(port: int):  # type: ignore[no-untyped-def]
    from pymavlink import mavutil

    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=190)


def _heartbeat(gcs, timeout_s: float = 20.0):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
        msg = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if msg is not None and msg.get_srcSystem() == 1:
            return msg
    raise AssertionError("no heartbeat from the daemon")


def _param(gcs, name: str, timeout_s: float = 10.0) -> float:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
        msg = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if msg is not None and msg.param_id == name:
            return float(msg.param_value)
    raise AssertionError(f"no PARAM_VALUE for {name}")
