"""Soak: 24 h of simulated time through the whole daemon, with periodic faults.

The target keeps manoeuvring (paper-sine's weave, run for a day); every 15 min a fault from
the rotation below is injected. Reported: simulated hours, wall time, resident memory at the
end of the first hour and at the end, every event the daemon announced against what the
(rotated) event log holds, the rotated log files, and whether any task died.
Pass criteria (issue 8): no task dies, memory grows ≤ 10% after warm-up, logs rotate, the
event log loses no event. Speed: 24 h in ≤ 10 min wall, quiet-equivalent (wall ×
2.41 / the yardstick ms), with the host's steal share over the run (benchmarks/hostload.py).
The yardstick is read before the run, after it, and every 30 simulated minutes inside it:
the run waits (its clock is virtual) while the reading runs, and the wall time reported is
the run's own, those pauses taken out. On a box whose speed flips every few seconds two
readings cannot stand for a 10-minute run; 50 spread over it stand for the share of each
state, as bench_sim's readings between its runs do (docs/sitl.md). Run:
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
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from autopilot.sim import simulate
from autopilot.vtime import VirtualTimeEventLoop
from sitl.scenario import FaultSpec, load_scenario

try:  # imported as benchmarks.soak (tests), or run as a script from benchmarks/
    from benchmarks import hostload
    from benchmarks.bench_sim import QUIET_YARDSTICK_MS, find_yardstick, mean_reading, yardstick_ms
except ModuleNotFoundError:
    import hostload  # type: ignore[import-not-found,no-redef]
    from bench_sim import QUIET_YARDSTICK_MS, find_yardstick, mean_reading, yardstick_ms  # type: ignore

ROTATION = ("target_silent", "gnss_both_lost", "actuator_link_lost", "gnss_degrade",
            "rudder_stuck", "controller_fault", "gnss_jump", "actuator_corrupt")
FAULT_EVERY_S = 900.0
FAULT_FOR_S = 30.0


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


READ_EVERY_S = 1800.0
"""Simulated seconds between the yardstick readings inside the run."""


def soak(hours: float, out_dir: Path, *, freeze_heap: bool = False,
         read_yardstick: Callable[[], float | None] | None = None) -> dict[str, Any]:
    """Run the soak and return its report (``freeze_heap``: as `autopilot sim` does in a
    process of its own; not inside a test process, which would keep its heap).

    ``read_yardstick`` is called every READ_EVERY_S of simulated time; its readings are
    the report's ``yardstick_during_ms`` and the wall time it took is left out of
    ``wall_s`` (``paused_s``)."""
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

    during: list[float | None] = []
    paused = [0.0]

    def on_step(report: Any) -> None:
        if int(report.t_s) % 3600 == 0:
            rss.append((report.t_s / 3600.0, _rss_mb()))
        if read_yardstick is not None and int(report.t_s) % int(READ_EVERY_S) == 0 \
                and report.t_s > 0:
            t0 = time.perf_counter()
            during.append(read_yardstick())
            paused[0] += time.perf_counter() - t0

    args = argparse.Namespace(
        scenario=sc, controller="bompc", duration=duration, seed=None, realtime=False,
        speed=1.0, gcs=[], out=None, json=False, no_plots=True, gnss_protocol="nmea",
        process_entry=freeze_heap, param=[
            "FS_RESUME=1", "FS_ACT_ACT=0"], rotate_mb=0.05, step_listeners=[on_step])
    wall0 = time.perf_counter()
    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        out = runner.run(simulate(args, out_dir))
    wall = time.perf_counter() - wall0 - paused[0]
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
        "paused_s": round(paused[0], 2), "yardstick_during_ms": during,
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
    report = soak(args.hours, out_dir, freeze_heap=True,
                  read_yardstick=None if ystick is None else lambda: yardstick_ms(ystick))
    steal = hostload.steal_share(ticks0, hostload.cpu_ticks())
    y1 = yardstick_ms(ystick)
    # The readings stand for the run's speed only where the host took little of the CPU.
    report["steal_share"] = None if steal is None else round(steal, 4)
    readings = [y0, *report["yardstick_during_ms"], y1]
    mean = mean_reading(readings)
    if mean is not None:  # issue 14: 24 h in ≤ 10 min quiet-equivalent
        ys = [float(y) for y in readings]  # type: ignore[arg-type]
        report["yardstick_ms"] = round(mean, 3)
        report["yardstick_range_ms"] = [round(min(ys), 3), round(max(ys), 3)]
        report["yardstick_readings"] = len(ys)
        report["wall_s_quiet_equivalent"] = round(
            report["wall_s"] * QUIET_YARDSTICK_MS / report["yardstick_ms"], 1)
        if args.hours == 24.0:  # the target is for the day; a shorter run is not scaled up
            report["speed_target"] = ("holds" if report["wall_s_quiet_equivalent"] <= 600.0
                                      else "does not hold") + " (24 h in <= 600 s)"
    del report["yardstick_during_ms"]  # in yardstick_ms's mean above
    print(json.dumps(report, indent=2))
    ok = (report["tasks_died"] == 0 and report["rc"] == 0 and report["rss_growth"] <= 0.10
          and report["log_files"] > 1 and report["events_in_log"] == report["events_announced"])
    print("soak:", "PASS" if ok else "FAIL", f"(folder {out_dir})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
