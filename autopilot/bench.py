"""`autopilot bench`: BOMPC step timing on the states of a paper-square run.

The states come from one closed-loop run of the scenario (own ship as the controller saw
it, the filtered target track); each repetition replays them through a fresh controller and
times every step with perf_counter. Like `autopilot sim`, this command wires the simulator
in (docs/architecture.md): it is a measurement tool, not part of the daemon.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def replay_states(scenario: str = "paper-square", seed: int | None = None
                  ) -> tuple[Any, list[tuple[Any, Any]]]:
    """(scenario, [(OwnShip, TargetTrack)] at each controller step) from a BOMPC run."""
    from mpc.types import OwnShip, TargetTrack
    from sitl.evaluate import run_scenario

    res = run_scenario(scenario, "bompc", seed=seed)
    s = res.series
    sc = res.scenario
    per = round(sc.control_period_s / sc.dt_s)
    states = []
    for k in range(0, s["t_s"].size - 1, per):
        t = float(s["t_s"][k])
        own = OwnShip(t, float(s["x_m"][k]), float(s["y_m"][k]), float(s["psi_rad"][k]),
                      float(s["u_mps"][k]), float(s["v_mps"][k]), float(s["r_rad_s"][k]),
                      float(s["n_rps"][k]), float(s["delta_rad"][k]))
        tgt = TargetTrack(t, float(s["est_x_m"][k]), float(s["est_y_m"][k]),
                          float(s["est_course_rad"][k]), float(s["est_speed_mps"][k]))
        states.append((own, tgt))
    return sc, states


def bench(scenario: str = "paper-square", solver: str | None = None, repeats: int = 5,
          coupling: str = "decoupled", overrides: dict[str, Any] | None = None,
          between: Callable[[], None] | None = None) -> dict[str, Any]:
    """Median over repeats of the per-step medians/p99, and the QP time per step.

    ``overrides`` are BompcParams fields for the replaying controller (the run that makes
    the states uses the scenario's own settings). ``between`` is called before the first
    repeat and after each one (benchmarks/bench_controller.py reads the yardstick there)."""
    from mpc.bompc import Bompc, BompcParams
    from mpc.vessel import load_vessel
    from sitl.scenario import resolve_vessel_path

    sc, states = replay_states(scenario)
    vessel = load_vessel(resolve_vessel_path(sc.source, sc.vessel.controller))
    chosen: dict[str, Any] = {"coupling": coupling, **(overrides or {})}
    if solver is not None:
        chosen["solver"] = solver
    params = BompcParams(**chosen)
    medians, p99s, qps = [], [], []
    if between is not None:
        between()
    for _ in range(repeats):
        ctrl = Bompc(vessel, sc.zone, params, sc.guidance)
        ctrl.reset(states[0][0])
        step_ms, qp_ms = [], []
        for own, tgt in states:
            t0 = time.perf_counter()
            sp = ctrl.step(own, tgt)
            step_ms.append((time.perf_counter() - t0) * 1e3)
            qp_ms.append(sp.detail.get("qp_ms", math.nan))
        medians.append(float(np.median(step_ms)))
        p99s.append(float(np.percentile(step_ms, 99)))
        qps.append(float(np.nanmedian(qp_ms)))
        if between is not None:
            between()
    return {"scenario": scenario, "solver": params.solver, "coupling": coupling,
            "overrides": dict(overrides or {}),
            "steps": len(states), "repeats": repeats,
            "step_ms_median": round(float(np.median(medians)), 3),
            "step_ms_p99": round(float(np.median(p99s)), 3),
            "qp_ms_median": round(float(np.median(qps)), 3),
            "repeat_step_ms_median": [round(v, 4) for v in medians],
            "repeat_step_ms_p99": [round(v, 4) for v in p99s]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `autopilot bench`."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--solver", default=None, help="qpsolvers backend (default daqp)")
    parser.add_argument("--scenario", default="paper-square")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--coupling", choices=("decoupled", "joint"), default="decoupled")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="a BompcParams field for the timed controller, e.g. "
                             "tail_steps=2 (repeatable)")


def _overrides(items: list[str]) -> dict[str, Any]:
    """FIELD=VALUE pairs as BompcParams keyword arguments, typed as the field's default."""
    import dataclasses

    from mpc.bompc import BompcParams

    defaults = {f.name: getattr(BompcParams(), f.name) for f in dataclasses.fields(BompcParams)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or key not in defaults:
            raise ValueError(f"--set {item!r}: expected FIELD=VALUE with a BompcParams field")
        kind = type(defaults[key])
        out[key] = (raw.lower() in ("1", "true", "yes")) if kind is bool else kind(raw)
    return out


def main(args: argparse.Namespace) -> int:
    """Run the benchmark and print its figures."""
    import qpsolvers

    if args.solver is not None and args.solver not in qpsolvers.available_solvers:
        print(f"autopilot bench: --solver {args.solver!r} is not installed "
              f"(installed: {', '.join(sorted(qpsolvers.available_solvers))})",
              file=sys.stderr)
        return 2
    if args.repeats < 1:
        print("autopilot bench: --repeats must be ≥ 1", file=sys.stderr)
        return 2
    try:
        overrides = _overrides(args.set)
    except ValueError as exc:
        print(f"autopilot bench: {exc}", file=sys.stderr)
        return 2
    out = bench(args.scenario, args.solver, args.repeats, args.coupling, overrides)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:16s} {v}")
    return 0
