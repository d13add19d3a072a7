"""Soak: 24 h of simulated time through the whole daemon, with periodic faults.

The target keeps manoeuvring (paper-sine's weave, run for a day); every 15 min a fault from
the rotation below is injected. Reported: simulated hours, wall time, resident memory at the
end of the first hour and at the end, every event the daemon announced against what the
(rotated) event log holds, the rotated log files, and whether any task died.
Pass criteria (issue 8): no task dies, memory grows ≤ 10% after warm-up, logs rotate, the
event log loses no event. Speed: 24 h in ≤ 10 min wall, quiet-equivalent (wall ×
2.41 / the yardstick ms, measured before and after the run), with the host's steal share over
the run (benchmarks/hostload.py): the two readings stand for the run's load only where that
share is small. Run:
.venv/bin/python benchmarks/soak.py [--hours H]
(also `make test-slow`, through tests/system/test_soak.py with a shorter run).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from autopilot.sim import simulate
from autopilot.vtime import VirtualTimeEventLoop
from sitl.scenario import FaultSpec, load_scenario

try:  # imported as benchmarks.soak (tests), or run as a script from benchmarks/
    from benchmarks import hostload
    from benchmarks.bench_sim import QUIET_YARDSTICK_MS, find_yardstick, yardstick_ms
except ModuleNotFoundError:
    import hostload  # type: ignore[import-not-found,no-redef]
    from bench_sim import QUIET_YARDSTICK_MS, find_yardstick, yardstick_ms  # type: ignore

ROTATION = ("target_silent", "gnss_both_lost", "actuator_link_lost", "gnss_degrade",
            "rudder_stuck", "controller_fault", "gnss_jump", "actuator_corrupt")
FAULT_EVERY_S = 900.0
FAULT_FOR_S = 30.0


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def soak(hours: float, out_dir: Path, *, freeze_heap: bool = False) -> dict[str, Any]:
    """Run the soak and return its report (``freeze_heap``: as `autopilot sim` does in a
    process of its own; not inside a test process, which would keep its heap)."""
    duration = hours * 3600.0
    sc = load_scenario("paper-sine")
    faults = []
    t, i = FAULT_EVERY_S / 2.0, 0
    while t + FAULT_FOR_S < duration:
        kind = ROTATION[i % len(ROTATION)]
        params: tuple[tuple[str, Any], ...] = (("quality", "float"),) if kind == "gnss_degrade" \
            else ()
        faults.append(FaultSpec(t, kind, FAULT_FOR_S, params))
        t += FAULT_EVERY_S
        i += 1
    sc = replace(sc, faults=tuple(faults))
    rss: list[tuple[float, float]] = []

    def on_step(report: Any) -> None:
        if int(report.t_s) % 3600 == 0:
            rss.append((report.t_s / 3600.0, _rss_mb()))

    args = argparse.Namespace(
        scenario=sc, controller="bompc", duration=duration, seed=None, realtime=False,
        speed=1.0, gcs=[], out=None, json=False, no_plots=True, gnss_protocol="nmea",
        process_entry=freeze_heap, param=[
            "FS_RESUME=1", "FS_ACT_ACT=0"], rotate_mb=0.05, step_listeners=[on_step])
    wall0 = time.perf_counter()
    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        out = runner.run(simulate(args, out_dir))
    wall = time.perf_counter() - wall0
    daemon = out["daemon"]
    files = sorted(out_dir.glob("events.jsonl*"))
    events = []
    for f in files:
        events += [json.loads(x) for x in f.read_text().splitlines()]
    announces = [e for e in events if e.get("event") == "announce"]
    died = [e for e in events if e.get("event") == "task_died"]
    warm = rss[1][1] if len(rss) > 1 else rss[0][1]
    end = rss[-1][1]
    return {
        "simulated_h": hours, "wall_s": round(wall, 1), "faults": len(faults),
        "rss_mb_after_1h": round(warm, 1), "rss_mb_end": round(end, 1),
        "rss_growth": round(end / warm - 1.0, 4), "events_announced": daemon.core.announced,
        "events_in_log": len(announces), "log_files": len(files), "tasks_died": len(died),
        "rc": out["rc"], "in_zone_fraction": out["result"].metrics["in_zone_fraction"],
    }


def main() -> int:
    """Run and print the report; exit 1 if a criterion fails."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--hours", type=float, default=24.0)
    p.add_argument("--out", default=None)
    p.add_argument("--yardstick", default=None, help="path of shared/bench/yardstick.py")
    args = p.parse_args()
    out_dir = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="soak-"))
    ystick = find_yardstick(args.yardstick)
    y0 = yardstick_ms(ystick)
    ticks0 = hostload.cpu_ticks()
    report = soak(args.hours, out_dir, freeze_heap=True)
    steal = hostload.steal_share(ticks0, hostload.cpu_ticks())
    y1 = yardstick_ms(ystick)
    # The two readings bound the run's load only where the host took little of it.
    report["steal_share"] = None if steal is None else round(steal, 4)
    if y0 is not None and y1 is not None:  # target (issue 14): 24 h in ≤ 10 min quiet-equivalent
        report["yardstick_ms"] = round((y0 + y1) / 2.0, 3)
        report["wall_s_quiet_equivalent"] = round(
            report["wall_s"] * QUIET_YARDSTICK_MS / report["yardstick_ms"], 1)
    print(json.dumps(report, indent=2))
    ok = (report["tasks_died"] == 0 and report["rc"] == 0 and report["rss_growth"] <= 0.10
          and report["log_files"] > 1 and report["events_in_log"] == report["events_announced"])
    print("soak:", "PASS" if ok else "FAIL", f"(folder {out_dir})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
