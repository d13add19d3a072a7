"""Wall time of `autopilot sim` (the whole daemon + simulator) and of `sitl run`.

Targets (issue 14): 600 s of paper-square through `autopilot sim --no-plots` in ≤ 3 s wall,
`sitl run --scenario paper-square` in ≤ 1.5 s, both quiet-equivalent: time × 2.41 /
yardstick ms, the yardstick (../shared/bench/yardstick.py, the MMG right-hand side in plain
floats) measured before and after the runs in this same process tree, its mean used.
Median of several runs, each a fresh process, so imports count as a user would see them:
with Python's bytecode cache, written by one untimed run first (an installed wheel has it
from pip; a checkout writes it on first use), in a temporary PYTHONPYCACHEPREFIX so the
checkout is left alone. --no-bytecode-cache compiles every module afresh in each run, as
under PYTHONDONTWRITEBYTECODE=1 without a cache.
One more run of each in this process splits the time: how much is the controller's step
(the sum of its solve times) and how much is everything else.
Run: .venv/bin/python benchmarks/bench_sim.py [--runs N] [--yardstick PATH]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parent.parent
QUIET_YARDSTICK_MS = 2.41
"""The yardstick on a quiet 2-core box; quiet-equivalent = time × this / yardstick now."""
SIM_TARGET_S = 3.0
RUN_TARGET_S = 1.5


def find_yardstick(given: str | None = None) -> Path | None:
    """The yardstick script: --yardstick, $BOMPC_YARDSTICK, or shared/bench/ beside the repo."""
    for cand in (given, os.environ.get("BOMPC_YARDSTICK")):
        if cand:
            return Path(cand)
    for base in (ROOT.parent, ROOT.parent.parent):
        path = base / "shared" / "bench" / "yardstick.py"
        if path.is_file():
            return path
    return None


def yardstick_ms(path: Path | None) -> float | None:
    """One yardstick reading (ms), or None without the script."""
    if path is None:
        return None
    out = subprocess.run([sys.executable, str(path)], check=True, capture_output=True,
                         text=True).stdout
    return float(out.split()[-1])


CPU_S: list[float] = []
"""CPU seconds (user + system) of each timed child, in order: on a shared box the wall
time includes waiting for a core, the CPU time does not."""


def _time(cmd: list[str], env: dict[str, str] | None = None) -> float:
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU_S.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return wall


def bytecode_env(pycache_dir: str | None) -> dict[str, str]:
    """The runs' environment: a bytecode cache in ``pycache_dir``, or none at all."""
    env = dict(os.environ)
    if pycache_dir is None:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env.pop("PYTHONPYCACHEPREFIX", None)
    else:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = pycache_dir
    return env


def _split_sim(scenario: str) -> tuple[float, float]:
    """(loop wall s, controller step s) of one in-process `autopilot sim` run."""
    from autopilot.sim import simulate
    from autopilot.vtime import VirtualTimeEventLoop

    args = argparse.Namespace(scenario=scenario, controller="bompc", duration=None, seed=None,
                              realtime=False, speed=1.0, gcs=[], json=True, no_plots=True,
                              gnss_protocol="nmea", param=[])
    with tempfile.TemporaryDirectory() as tmp, \
            asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        out = runner.run(simulate(args, Path(tmp)))
    return out["wall_s"], float(out["result"].step_ms.sum()) / 1000.0


def _split_run(scenario: str) -> tuple[float, float]:
    """(closed-loop wall s, controller step s) of one in-process `sitl run`."""
    from sitl.evaluate import run_scenario

    res = run_scenario(scenario, "bompc")
    return res.metrics["wall_s"], float(res.step_ms.sum()) / 1000.0


def _line(name: str, times: list[float], ys: float | None, target_s: float,
          cpu: list[float] | None = None) -> str:
    med = statistics.median(times)
    runs = ", ".join(f"{t:.2f}" for t in times)
    if cpu:
        runs += f"; CPU median {statistics.median(cpu):.2f} s"
    if ys is None:
        return f"{name}: median {med:.2f} s wall (runs: {runs}); no yardstick found"
    q = med * QUIET_YARDSTICK_MS / ys
    verdict = "holds" if q <= target_s else "does not hold"
    return (f"{name}: median {med:.2f} s wall (runs: {runs}) = {q:.2f} s quiet-equivalent "
            f"(target ≤ {target_s:g} s: {verdict})")


def main() -> None:
    """Time both commands, print medians, yardstick and quiet-equivalents."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--scenario", default="paper-square")
    p.add_argument("--yardstick", default=None, help="path of shared/bench/yardstick.py")
    p.add_argument("--no-split", action="store_true",
                   help="skip the in-process runs that measure the controller's share")
    p.add_argument("--json", action="store_true", help="also print the figures as JSON")
    p.add_argument("--no-bytecode-cache", action="store_true",
                   help="compile every module in every run (no __pycache__ anywhere)")
    args = p.parse_args()
    ypath = find_yardstick(args.yardstick)
    with tempfile.TemporaryDirectory() as tmp:
        env = bytecode_env(None if args.no_bytecode_cache else str(Path(tmp) / "pycache"))
        sim_cmd = [str(BIN / "autopilot"), "sim", "--scenario", args.scenario, "--no-plots",
                   "--duration", "1"]
        run_cmd = [str(BIN / "sitl"), "run", "--scenario", args.scenario]
        if not args.no_bytecode_cache:  # write the cache: short runs import the same modules
            _time([*sim_cmd, "--out", str(Path(tmp) / "warm")], env)
            _time([*run_cmd, "--duration", "1"], env)
        y0 = yardstick_ms(ypath)
        CPU_S.clear()
        sim = [_time([*sim_cmd[:-2], "--out", str(Path(tmp) / f"r{i}")], env)
               for i in range(args.runs)]
        sim_cpu = CPU_S[:]
        CPU_S.clear()
        run = [_time(run_cmd, env) for _ in range(args.runs)]
        run_cpu = CPU_S[:]
        y1 = yardstick_ms(ypath)
    ys = None if y0 is None or y1 is None else (y0 + y1) / 2.0
    if ys is not None:
        print(f"yardstick: {ys:.3f} ms (before {y0:.3f}, after {y1:.3f}; quiet "
              f"{QUIET_YARDSTICK_MS} ms)")
    print("bytecode cache: " + ("none (every module compiled in every run)"
                                if args.no_bytecode_cache else "written by an untimed run"))
    print(_line(f"autopilot sim {args.scenario} --no-plots", sim, ys, SIM_TARGET_S, sim_cpu))
    print(_line(f"sitl run {args.scenario}", run, ys, RUN_TARGET_S, run_cpu))
    report: dict[str, object] = {"yardstick_ms": ys, "sim_s": sim, "run_s": run,
                                 "sim_cpu_s": sim_cpu, "run_cpu_s": run_cpu}
    if not args.no_split:
        for name, fn in (("autopilot sim", _split_sim), ("sitl run", _split_run)):
            loop_s, ctrl_s = fn(args.scenario)
            print(f"  {name} in-process: closed loop {loop_s:.2f} s wall, of which the "
                  f"controller's step {ctrl_s:.2f} s ({ctrl_s / loop_s:.0%}), the rest "
                  f"{loop_s - ctrl_s:.2f} s")
            report[f"{name} split"] = {"loop_s": loop_s, "controller_s": ctrl_s}
    if args.json:
        print(json.dumps(report))


if __name__ == "__main__":
    main()
