"""Benchmark the MMG model: one single-state evaluation and a 600 s run at 10 Hz.

Targets (issue 3): (a) <= 10 µs per single-state model evaluation, (b) <= 0.5 s for a
600 s closed-loop simulation at 10 Hz (RK4, actuator limits, a zig-zag-like command).
Prints the median of several runs, wall and quiet-equivalent (time × 2.41 / yardstick ms,
the yardstick, ../shared/bench/yardstick.py, read before each benchmark and after the last;
their mean scales all three, as in bench_sim), with the host's steal share (hostload.py);
the targets are judged on the quiet-equivalents (on wall time where there is no yardstick).
``python benchmarks/bench_model.py [--vessel NAME] [--yardstick PATH]``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpc.environment import Environment
from mpc.integrate import rk4_step, simulate
from mpc.mmg import derivatives
from mpc.vessel import load_vessel

try:  # run as a script from benchmarks/, or imported as benchmarks.bench_model
    import hostload  # type: ignore[import-not-found]
    from bench_sim import QUIET_YARDSTICK_MS, find_yardstick, mean_reading, yardstick_ms  # type: ignore
except ModuleNotFoundError:
    from benchmarks import hostload
    from benchmarks.bench_sim import QUIET_YARDSTICK_MS, find_yardstick, mean_reading, yardstick_ms

TARGET_EVAL_US = 10.0
TARGET_SIM_S = 0.5


def bench_eval(vessel_name: str, repeats: int = 7, number: int = 20000) -> tuple[float, float]:
    """(median, best) µs of one derivatives() call on a single state (shape (6,))."""
    v = load_vessel(vessel_name)
    env = Environment(wind_speed_mps=7.0, current_speed_mps=0.5, current_to_rad=math.pi)
    state = np.array([v.service_speed_mps, 0.01, 0.001, 10.0, 5.0, 0.3])
    derivatives(state, v.n_max_rps * 0.7, 0.1, v, env)  # warm the per-vessel constants
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            derivatives(state, v.n_max_rps * 0.7, 0.1, v, env)
        runs.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(runs), min(runs)


def bench_sim(vessel_name: str, repeats: int = 5) -> tuple[float, float]:
    """(median, best) seconds of a 600 s run at 10 Hz (6000 RK4 steps, actuators on)."""
    v = load_vessel(vessel_name)
    env = Environment(wind_speed_mps=7.0, current_speed_mps=0.5, current_to_rad=math.pi)
    n0 = 0.7 * v.n_max_rps
    x0 = np.array([v.service_speed_mps, 0.0, 0.0, 0.0, 0.0, 0.0])

    def command(t: float, s: np.ndarray) -> tuple[float, float]:
        return n0, (0.3 if math.sin(2 * math.pi * t / 120.0) >= 0 else -0.3)

    simulate(x0, 0.1, 10.0, v, env, command=command)  # warm-up (step check is cached)
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        simulate(x0, 0.1, 600.0, v, env, command=command)
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs), min(runs)


def bench_batch(vessel_name: str, batch: int = 1000, repeats: int = 7) -> float:
    """Median ms of one RK4 step of a batch (MPC rollouts use this path)."""
    v = load_vessel(vessel_name)
    x = np.tile([v.service_speed_mps, 0.0, 0.0, 0.0, 0.0, 0.0], (batch, 1))
    n = np.full(batch, 0.7 * v.n_max_rps)
    d = np.linspace(-0.5, 0.5, batch)
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rk4_step(x, n, d, 0.1, v)
        runs.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(runs)


def main() -> int:
    """Run the benchmarks and print the figures; exit 1 when a target is missed."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--vessel", default="dtmb5415")
    parser.add_argument("--yardstick", default=None, help="path of shared/bench/yardstick.py")
    args = parser.parse_args()
    ypath = find_yardstick(args.yardstick)
    sticks = [yardstick_ms(ypath)]
    ticks0 = hostload.cpu_ticks()
    eval_us, eval_best = bench_eval(args.vessel)
    sticks.append(yardstick_ms(ypath))
    sim_s, sim_best = bench_sim(args.vessel)
    sticks.append(yardstick_ms(ypath))
    batch_ms = bench_batch(args.vessel)
    ticks1 = hostload.cpu_ticks()
    sticks.append(yardstick_ms(ypath))
    mean = mean_reading(sticks)
    scale = None if mean is None else QUIET_YARDSTICK_MS / mean

    def quiet(value: float, unit: str) -> str:
        return "" if scale is None else f" = {value * scale:.3f} {unit} quiet-equivalent"

    print(f"vessel {args.vessel}")
    print("yardstick: " + ("none found (times are wall only)" if scale is None else
                           f"{', '.join(f'{y:.3f}' for y in sticks if y is not None)} ms, "
                           f"mean {mean:.3f} (quiet {QUIET_YARDSTICK_MS} ms)"))
    print(f"(a) single-state model evaluation: {eval_us:.2f} us median{quiet(eval_us, 'us')} "
          f"(best {eval_best:.2f}; target <= {TARGET_EVAL_US:g} us)")
    print(f"(b) 600 s simulation at 10 Hz:     {sim_s:.3f} s median{quiet(sim_s, 's')} "
          f"(best {sim_best:.3f}; target <= {TARGET_SIM_S:g} s)")
    print(f"    batch RK4 step, 1000 states:   {batch_ms:.2f} ms median{quiet(batch_ms, 'ms')}")
    print(hostload.describe(hostload.steal_share(ticks0, ticks1)))
    k = 1.0 if scale is None else scale
    ok = eval_us * k <= TARGET_EVAL_US and sim_s * k <= TARGET_SIM_S
    print("targets: " + ("both hold" if ok else "missed"))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
