"""The standard campaign (campaigns/standard.toml) on a local cluster of 1 and of 2 workers.

Prints the wall time of each, the yardstick (../shared/bench/yardstick.py, median of 7)
taken before, between and after (their mean scales the quiet-equivalents), the ratio of
the 2-worker time to half the 1-worker time (ideal 1.0; the bound is 1.3), and the host's
steal share during each run (benchmarks/hostload.py). Each run starts from an empty
results folder. Heavy:
run it alone. ``python benchmarks/campaign_scaling.py [--spec FILE] [--out DIR] [--yardstick PATH]``
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

try:  # run as a script from benchmarks/, or imported as benchmarks.campaign_scaling
    import hostload  # type: ignore[import-not-found]
    from bench_sim import QUIET_YARDSTICK_MS, find_yardstick, mean_reading, yardstick_ms  # type: ignore
except ModuleNotFoundError:
    from benchmarks import hostload
    from benchmarks.bench_sim import QUIET_YARDSTICK_MS, find_yardstick, mean_reading, yardstick_ms

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(REPO / "campaigns" / "standard.toml"))
    ap.add_argument("--out", default=str(REPO / "runs" / "campaign-scaling"))
    ap.add_argument("--yardstick", default=None, help="path of shared/bench/yardstick.py")
    args = ap.parse_args()
    ystick = find_yardstick(args.yardstick)

    from sitl.campaign import load_spec, run_campaign

    spec = load_spec(args.spec)
    sticks = [yardstick_ms(ystick)]
    walls, steal = {}, {}
    for workers in (1, 2):
        out = Path(args.out) / f"workers-{workers}"
        shutil.rmtree(out, ignore_errors=True)
        ticks = hostload.cpu_ticks()
        t0 = time.perf_counter()
        outcome = run_campaign(spec, out, workers=workers)
        walls[workers] = time.perf_counter() - t0
        steal[workers] = hostload.steal_share(ticks, hostload.cpu_ticks())
        print(f"{workers} worker(s): {outcome.ran} runs, {outcome.failed} failed, "
              f"{walls[workers]:.1f} s wall", flush=True)
        sticks.append(yardstick_ms(ystick))
    mean = mean_reading(sticks)
    ratio = walls[2] / (walls[1] / 2.0)
    result = {"runs": outcome.total, "wall_1_worker_s": round(walls[1], 1),
              "wall_2_workers_s": round(walls[2], 1), "ratio_to_ideal_half": round(ratio, 3),
              "yardstick_ms": sticks,
              "steal_share": {f"{w}_worker{'s' if w > 1 else ''}": None if v is None
                              else round(v, 4) for w, v in steal.items()},
              "yardstick_mean_ms": None if mean is None else round(mean, 3)}
    if mean is not None:
        scale = QUIET_YARDSTICK_MS / mean
        result["quiet_equivalent_1_worker_s"] = round(walls[1] * scale, 1)
        result["quiet_equivalent_2_workers_s"] = round(walls[2] * scale, 1)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
