"""`sitl serve` and `autopilot run` as two processes over ptys, watched by a ground station.

This is how a developer runs the daemon against the simulator: the simulator exposes the
boat's devices on serial ptys in real time, the daemon is started on the shipped sim config,
and a MAVLink client (pymavlink's mavutil, its own process-wide state) arms the boat, selects
FOLLOW and sees it follow the target. About 60 s of wall time.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

from tests.helpers.paths import BIN, REPO, free_udp_port
from tests.helpers.serve import _config, _stop

FOLLOW = 6


def test_sitl_serve_and_autopilot_run_follow_the_target(tmp_path: Path) -> None:
    """Two processes over ptys: the client arms, selects FOLLOW, and sees the boat follow."""
    from pymavlink import mavutil

    port = free_udp_port()
    cfg = _config(tmp_path, port)
    ptys = tmp_path / "ptys.toml"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    serve = subprocess.Popen(
        [str(BIN / "sitl"), "serve", "--config", str(cfg), "--link-dir", str(tmp_path / "dev"),
         "--ptys-file", str(ptys), "--duration", "120"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    daemon: subprocess.Popen[bytes] | None = None
    try:
        deadline = time.monotonic() + 30
        while not ptys.exists():
            assert serve.poll() is None, serve.stdout.read().decode() if serve.stdout else ""
            assert time.monotonic() < deadline, "sitl serve wrote no ptys file"
            time.sleep(0.2)
        daemon = subprocess.Popen([str(BIN / "autopilot"), "run", "--config", str(cfg)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                         source_component=190)
        modes: list[int] = []
        ranges: list[float] = []
        armed = False
        t_end = time.monotonic() + 60
        next_beat = next_cmd = 0.0
        while time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_beat:
                gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                       mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_beat = now + 1.0
            if now >= next_cmd:
                if not armed:
                    gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                elif not modes or modes[-1] != FOLLOW:
                    gcs.mav.command_long_send(1, 1, 176, 0, 1, FOLLOW, 0, 0, 0, 0, 0)
                next_cmd = now + 2.0
            msg = gcs.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.get_srcSystem() == 1:
                armed = bool(msg.base_mode & 128)
                modes.append(msg.custom_mode)
            elif kind == "NAMED_VALUE_FLOAT" and msg.name == "RANGE_M" and modes[-1:] == [FOLLOW]:
                ranges.append(msg.value)
        follow_beats = sum(1 for m in modes if m == FOLLOW)
        assert follow_beats >= 20, modes[-30:]
        assert modes[-1] == FOLLOW
        # Following: the range is held around the zone (3-7 m on the 2 m model).
        assert ranges and min(ranges[-10:]) >= 2.0 and max(ranges[-10:]) <= 9.0, ranges[-10:]
    finally:
        rc_daemon = _stop(daemon) if daemon is not None else None
        _stop(serve)
    assert rc_daemon == 0, daemon.stderr.read().decode() if daemon and daemon.stderr else ""


@pytest.mark.parametrize("config", ["sim.toml", "sim-ais.toml", "sim-radar.toml"])
def test_shipped_sim_configs_are_valid(config: str) -> None:
    """Every sim config the package ships passes `autopilot config check`."""
    result = subprocess.run([str(BIN / "autopilot"), "config", "check",
                             str(REPO / "sitl" / "configs" / config)],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "config OK\n"
