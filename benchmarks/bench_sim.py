"""Wall time of `autopilot sim` (the whole daemon + simulator) and of `sitl run`.

Targets (issue 14): 600 s of paper-square through `autopilot sim --no-plots` in ≤ 3 s wall,
`sitl run --scenario paper-square` in ≤ 1.5 s, both quiet-equivalent: time × 2.41 /
yardstick ms, the yardstick (../shared/bench/yardstick.py, the MMG right-hand side in plain
floats) measured in this same process tree before the first run and after every run; the
verdict is on the median time over the mean of the series' readings. A reading is a 30 ms
sample; on a box whose speed flips between two states every few seconds (as this shared
one does), one reading catches one state, a run meets both, and the mean of many readings
stands for the share of each. Each run scaled by the two readings around it is printed
too, as the spread. So is the host's steal share over each series
(benchmarks/hostload.py): a verdict is worth its quiet-equivalent only where that share is
small.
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

try:  # run as a script from benchmarks/, or imported as benchmarks.bench_sim
    import hostload  # type: ignore[import-not-found]
except ModuleNotFoundError:
    from benchmarks import hostload

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parent.parent
QUIET_YARDSTICK_MS = 2.41
"""The yardstick on a quiet 2-core box; quiet-equivalent = time × this / yardstick now."""
SIM_TARGET_S = 3.0
RUN_TARGET_S = 1.5


def find_yardstick(given: str | None = None) -> Path | None:
    """The yardstick script: --yardstick, $BOMPC_YARDSTICK, or shared/bench/ beside the repo
    (None if there is none there). A path given that is not a file ends the benchmark with
    a one-line error, before anything is timed."""
    env = os.environ.get("BOMPC_YARDSTICK")
    for source, cand in (("--yardstick", given), ("BOMPC_YARDSTICK", env)):
        if cand:
            if not Path(cand).is_file():
                raise SystemExit(f"{source} {cand}: no such file (the path of "
                                 "shared/bench/yardstick.py)")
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


def mean_reading(sticks: list[float | None]) -> float | None:
    """The mean of a series' yardstick readings, which every benchmark's verdict scales by
    (quiet-equivalent = time × QUIET_YARDSTICK_MS / this); None if a reading is missing
    (no yardstick script) or there is none."""
    if not sticks or any(y is None for y in sticks):
        return None
    return statistics.fmean(float(y) for y in sticks)  # type: ignore[arg-type]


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


def scaled(times: list[float], sticks: list[float | None]) -> list[float] | None:
    """Each run's quiet-equivalent: its time × the quiet yardstick / the mean of the readings
    before and after it (``sticks`` has one more entry than ``times``); None if any is
    missing."""
    if len(sticks) != len(times) + 1 or any(y is None for y in sticks):
        return None
    ys = [float(y) for y in sticks]  # type: ignore[arg-type]
    return [t * QUIET_YARDSTICK_MS / ((ys[i] + ys[i + 1]) / 2.0) for i, t in enumerate(times)]


def _line(name: str, times: list[float], sticks: list[float | None], target_s: float,
          cpu: list[float] | None = None, steal: float | None = None) -> str:
    med = statistics.median(times)
    runs = ", ".join(f"{t:.2f}" for t in times)
    if cpu:
        runs += f"; CPU median {statistics.median(cpu):.2f} s"
    quiet = scaled(times, sticks)
    if quiet is None:
        return f"{name}: median {med:.2f} s wall (runs: {runs}); no yardstick found"
    ys = mean_reading(sticks)
    assert ys is not None  # scaled() has checked every reading
    q = med * QUIET_YARDSTICK_MS / ys
    verdict = "holds" if q <= target_s else "does not hold"
    each = ", ".join(f"{v:.2f}" for v in quiet)
    return (f"{name}: median {med:.2f} s wall (runs: {runs}) = {q:.2f} s quiet-equivalent "
            f"at the series' mean yardstick {ys:.3f} ms (target ≤ {target_s:g} s: "
            f"{verdict}); each run by the readings around it: {each}; "
            f"{hostload.describe(steal)}")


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
        sim_sticks = [yardstick_ms(ypath)]
        CPU_S.clear()
        ticks0 = hostload.cpu_ticks()
        sim = []
        for i in range(args.runs):
            sim.append(_time([*sim_cmd[:-2], "--out", str(Path(tmp) / f"r{i}")], env))
            sim_sticks.append(yardstick_ms(ypath))
        ticks1 = hostload.cpu_ticks()
        sim_cpu = CPU_S[:]
        CPU_S.clear()
        run_sticks = [sim_sticks[-1]]
        run = []
        for _ in range(args.runs):
            run.append(_time(run_cmd, env))
            run_sticks.append(yardstick_ms(ypath))
        ticks2 = hostload.cpu_ticks()
        run_cpu = CPU_S[:]
    sim_steal = hostload.steal_share(ticks0, ticks1)
    run_steal = hostload.steal_share(ticks1, ticks2)
    readings = [y for y in sim_sticks + run_sticks[1:] if y is not None]
    if readings:
        print(f"yardstick: {len(readings)} readings, mean {statistics.fmean(readings):.3f} ms, "
              f"median {statistics.median(readings):.3f}, {min(readings):.3f}-"
              f"{max(readings):.3f} (quiet {QUIET_YARDSTICK_MS} ms)")
    print("bytecode cache: " + ("none (every module compiled in every run)"
                                if args.no_bytecode_cache else "written by an untimed run"))
    print(_line(f"autopilot sim {args.scenario} --no-plots", sim, sim_sticks, SIM_TARGET_S,
                sim_cpu, sim_steal))
    print(_line(f"sitl run {args.scenario}", run, run_sticks, RUN_TARGET_S, run_cpu,
                run_steal))
    report: dict[str, object] = {
        "yardstick_ms": {"sim": sim_sticks, "run": run_sticks}, "sim_s": sim, "run_s": run,
        "sim_quiet_equivalent_s": scaled(sim, sim_sticks),
        "run_quiet_equivalent_s": scaled(run, run_sticks),
        "sim_cpu_s": sim_cpu, "run_cpu_s": run_cpu,
        "steal_share": {"sim": sim_steal, "run": run_steal}}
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
