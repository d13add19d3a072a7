"""One BLAS thread in the daemon whatever the solver, checked in the running process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.helpers.daemon import _config
from tests.helpers.paths import BIN, free_udp_port


@pytest.mark.parametrize("solver", ["clarabel", "daqp"])
def test_running_daemon_reports_one_blas_thread(tmp_path: Path, solver: str) -> None:
    """`autopilot run` with no thread variables in its environment: every BLAS/OpenMP pool
    in the process is at one thread (threadpoolctl's view, written to status.json)."""
    port = free_udp_port()
    cfg = _config(tmp_path, port)
    cfg.write_text(cfg.read_text() + f'\n[control]\nsolver = "{solver}"\n')
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    # Without the daemon's limit, a process here runs BLAS with one thread per core.
    unlimited = subprocess.run(
        [str(BIN / "python"), "-c", "import numpy, scipy.linalg, clarabel; from threadpoolctl "
         "import threadpool_info; print(max(p['num_threads'] for p in threadpool_info()))"],
        env=env, capture_output=True, text=True, timeout=60, check=True)
    assert int(unlimited.stdout) == os.cpu_count()
    proc = subprocess.Popen([str(BIN / "autopilot"), "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    status_file = tmp_path / "logs" / "status.json"
    try:
        deadline = time.monotonic() + 30
        status = None
        while time.monotonic() < deadline and status is None:
            time.sleep(0.3)
            assert proc.poll() is None
            if status_file.exists():
                status = json.loads(status_file.read_text())
        assert status is not None, "no status file"
        assert status["blas_threads"] == 1
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0


def test_daemon_limits_the_pools_of_this_process() -> None:
    """Building the daemon in-process leaves every loaded pool at one thread."""
    from threadpoolctl import threadpool_info

    from autopilot.config import parse_config
    from autopilot.daemon import Daemon

    Daemon(parse_config('[control]\nsolver = "clarabel"\n'), log_dir=None)
    pools = threadpool_info()
    assert pools and all(p["num_threads"] == 1 for p in pools), pools
