"""BOMPC step timing on paper-square states (`autopilot bench`'s replay), with its verdict.

Targets (issue 13): step median ≤ 0.5 ms and p99 ≤ 2 ms quiet-equivalent, time × 2.41 /
yardstick ms. The yardstick (../shared/bench/yardstick.py, found as bench_sim finds it) is
read before the first repeat and after every repeat; the verdict is on the median over the
repeats scaled by the mean of those readings, as bench_sim's is (docs/sitl.md, "Measuring
on a box that flips between two speeds"), and the host's steal share over the repeats is
printed beside it (benchmarks/hostload.py). Each repeat replays the same 600 states through
a fresh controller; the states come from one closed-loop run first (untimed).
Run: .venv/bin/python benchmarks/bench_controller.py [--solver NAME] [--repeats N]
[--yardstick PATH] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

from autopilot.bench import bench

try:  # run as a script from benchmarks/, or imported as benchmarks.bench_controller
    import hostload  # type: ignore[import-not-found]
    from bench_sim import QUIET_YARDSTICK_MS, find_yardstick, mean_reading, yardstick_ms  # type: ignore
except ModuleNotFoundError:
    from benchmarks import hostload
    from benchmarks.bench_sim import QUIET_YARDSTICK_MS, find_yardstick, mean_reading, yardstick_ms

MEDIAN_TARGET_MS = 0.5
P99_TARGET_MS = 2.0


def verdict(out: dict[str, Any], sticks: list[float | None], steal: float | None) -> str:
    """One line: the step's median and p99 (medians over the repeats) as wall and
    quiet-equivalent milliseconds at the mean of ``sticks``, each against its target."""
    head = (f"{out['solver']} ({out['coupling']}), {out['steps']} steps × {out['repeats']} "
            f"repeats: step median {out['step_ms_median']:.3f} ms, p99 "
            f"{out['step_ms_p99']:.3f} ms wall")
    mean = mean_reading(sticks)
    if mean is None:
        return head + "; no yardstick found, so no quiet-equivalent and no verdict"
    ys = [float(y) for y in sticks]  # type: ignore[arg-type]
    scale = QUIET_YARDSTICK_MS / mean
    med, p99 = out["step_ms_median"] * scale, out["step_ms_p99"] * scale
    ok_med = "holds" if med <= MEDIAN_TARGET_MS else "does not hold"
    ok_p99 = "holds" if p99 <= P99_TARGET_MS else "does not hold"
    return (f"{head} = median {med:.3f} ms ({ok_med}: ≤ {MEDIAN_TARGET_MS:g}), p99 "
            f"{p99:.3f} ms ({ok_p99}: ≤ {P99_TARGET_MS:g}) quiet-equivalent at the mean "
            f"yardstick {mean:.3f} ms of {len(ys)} readings "
            f"({min(ys):.3f}-{max(ys):.3f}); {hostload.describe(steal)}")


class Readings:
    """The yardstick read before the first repeat and after each one (``bench``'s
    ``between`` hook), and the host's steal share over the repeats alone: the windows from
    the end of each reading to the end of the next repeat."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.sticks: list[float | None] = []
        self._ticks: list[hostload.CpuTicks | None] = []

    def __call__(self) -> None:
        if self.sticks:  # a repeat has just ended: close its window before the reading
            self._ticks.append(hostload.cpu_ticks())
        self.sticks.append(yardstick_ms(self.path))
        self._ticks.append(hostload.cpu_ticks())

    def steal(self) -> float | None:
        """The mean steal share of the repeats' windows (they are of equal length)."""
        # The last reading opens a window no repeat closes: the pairs are one short.
        shares = [hostload.steal_share(a, b)
                  for a, b in zip(self._ticks[0::2], self._ticks[1::2], strict=False)]
        known = [v for v in shares if v is not None]
        return statistics.fmean(known) if known else None


def main() -> None:
    """Print the figures for the default solver (and any given with --solver)."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--solver", action="append", default=[])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--coupling", default="decoupled", choices=("decoupled", "joint"))
    p.add_argument("--yardstick", default=None, help="path of shared/bench/yardstick.py")
    p.add_argument("--json", action="store_true", help="also print the figures as JSON")
    args = p.parse_args()
    ypath = find_yardstick(args.yardstick)
    for solver in args.solver or [None]:
        readings = Readings(ypath)
        out = bench("paper-square", solver, args.repeats, args.coupling, between=readings)
        steal = readings.steal()
        print(verdict(out, readings.sticks, steal), flush=True)
        if args.json:
            out["yardstick_ms"] = readings.sticks
            out["steal_share"] = None if steal is None else round(steal, 4)
            print(json.dumps(out))


if __name__ == "__main__":
    main()
