"""The shipped simulator config made private to one test, and a clean stop of a process."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

from tests.helpers.paths import REPO

SIM_CONFIG = REPO / "sitl" / "configs" / "sim.toml"


def _config(tmp: Path, port: int) -> Path:
    text = SIM_CONFIG.read_text()
    text = text.replace("/tmp/bompc-sitl", str(tmp / "dev"))
    text = text.replace("udpin:0.0.0.0:14550", f"udpin:127.0.0.1:{port}")
    text = text.replace('dir = "logs"', f'dir = "{tmp / "logs"}"')
    path = tmp / "sim.toml"
    path.write_text(text)
    return path


def _stop(proc: subprocess.Popen[bytes]) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()
    return proc.returncode
