"""BOMPC step timing on paper-square states: median of several runs of `autopilot bench`.

Targets: step median ≤ 0.5 ms and p99 ≤ 2 ms quiet-equivalent on the 2-core machine. The
machine yardstick (../shared/bench/yardstick.py, 2.41 ms on a quiet box) is taken in the
same run, before and after, and each timing is also printed as its quiet-equivalent,
time × 2.41 / yardstick (the mean of the two yardsticks).
Run: .venv/bin/python benchmarks/bench_controller.py [--solver NAME] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from autopilot.bench import bench

QUIET_YARDSTICK_MS = 2.41
YARDSTICK = Path(__file__).resolve().parents[1].parent.parent / "shared" / "bench" / "yardstick.py"


def yardstick_ms(path: Path = YARDSTICK) -> float | None:
    """The yardstick's milliseconds, or None where the shared bench is not present."""
    if not path.is_file():
        return None
    out = subprocess.run([sys.executable, str(path)], capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip())


def main() -> None:
    """Print the figures for the default solver (and any given with --solver)."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--solver", action="append", default=[])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--coupling", default="decoupled", choices=("decoupled", "joint"))
    p.add_argument("--yardstick", type=Path, default=YARDSTICK)
    args = p.parse_args()
    for solver in args.solver or [None]:
        y0 = yardstick_ms(args.yardstick)
        out = bench("paper-square", solver, args.repeats, args.coupling)
        y1 = yardstick_ms(args.yardstick)
        if y0 is not None and y1 is not None:
            y = 0.5 * (y0 + y1)
            out["yardstick_ms"] = [y0, y1]
            for key in ("step_ms_median", "step_ms_p99", "qp_ms_median"):
                out[key + "_quiet"] = round(out[key] * QUIET_YARDSTICK_MS / y, 3)
        print(json.dumps(out))


if __name__ == "__main__":
    main()
