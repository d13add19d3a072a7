"""kill -9: the event log and the persisted parameters survive; a restart is disarmed in HOLD."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

from tests.helpers.daemon import _config, _gcs, _heartbeat, _param
from tests.helpers.paths import BIN, free_udp_port

HOLD = 4


def test_kill_9_loses_nothing_and_restart_is_safe(tmp_path: Path) -> None:
    """After SIGKILL the logs parse, the set parameter is kept, and the restart is disarmed."""
    port = free_udp_port()
    cfg = _config(tmp_path, port)
    proc = subprocess.Popen([str(BIN / "autopilot"), "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        gcs = _gcs(port)
        _heartbeat(gcs)
        gcs.mav.param_set_send(1, 1, b"MPC_Q2", 2.5, 9)  # MAV_PARAM_TYPE_REAL32
        assert abs(_param(gcs, "MPC_Q2") - 2.5) < 1e-6
        params_file = tmp_path / "config.params.json"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and (
                not params_file.exists() or "MPC_Q2" not in params_file.read_text()):
            time.sleep(0.1)
        time.sleep(1.5)  # let the event log take a few more records
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    events = (tmp_path / "logs" / "events.jsonl").read_text().splitlines()
    assert events and all(json.loads(line) for line in events)  # every line whole
    assert any(json.loads(e).get("event") == "param_set" for e in events)
    assert json.loads(params_file.read_text())["params"]["MPC_Q2"] == 2.5

    proc = subprocess.Popen([str(BIN / "autopilot"), "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        gcs = _gcs(port)
        hb = _heartbeat(gcs)
        assert not hb.base_mode & 128  # disarmed
        assert hb.custom_mode == HOLD
        assert abs(_param(gcs, "MPC_Q2") - 2.5) < 1e-6  # the persisted value came back
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=20)
    assert rc == 0
