"""`sitl` runs its BLAS with one thread, as the daemon does, unless the user set a number."""

from __future__ import annotations

import os
import subprocess

import pytest

from tests.helpers.paths import BIN

VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
# A `sitl` command (the vessel list: no simulation), then the libraries the evaluator
# loads, then the largest thread count threadpoolctl sees among the loaded pools.
PROBE = ("from sitl.cli import main; main(['vessel', 'list']); import numpy, scipy.linalg; "
         "from threadpoolctl import threadpool_info; "
         "print(max(p['num_threads'] for p in threadpool_info()))")
COUNT = ("import numpy, scipy.linalg; from threadpoolctl import threadpool_info; "
         "print(max(p['num_threads'] for p in threadpool_info()))")


def _threads(code: str, env: dict[str, str]) -> int:
    out = subprocess.run([str(BIN / "python"), "-c", code], env=env, capture_output=True,
                         text=True, timeout=60, check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: one thread either way")
def test_sitl_loads_blas_with_one_thread_and_keeps_a_users_number() -> None:
    env = {k: v for k, v in os.environ.items() if k not in VARIABLES}
    assert _threads(COUNT, env) == os.cpu_count()  # without the setting: one a core
    assert _threads(PROBE, env) == 1
    assert _threads(PROBE, {**env, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}) == 2
