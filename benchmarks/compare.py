"""BOMPC against the PID over scenarios and seeds: the per-scenario mean ratios.

For each scenario and seed both controllers run on the same noise (sitl.evaluate.run_many),
one run at a time. Printed per scenario: the means over seeds of BOMPC / PID for range RMS,
rudder travel, propeller travel and propeller energy; both minimum ranges (worst seed); and
BOMPC's settling time, in-zone share and steady-state (last-third) figures. ``--json FILE``
keeps every run's metrics.

Run: .venv/bin/python benchmarks/compare.py [--scenarios A B ...] [--seeds 1 2 3] [--json F]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from sitl.evaluate import run_many

DEFAULT = ["paper-square", "paper-sine", "u-turn", "stop-and-go", "straight", "cross-set"]


def _ratio(b: dict, p: dict, key: str) -> float:
    bv, pv = b.get(key), p.get(key)
    return float(bv) / float(pv) if bv is not None and pv else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=DEFAULT)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    runs: dict[str, dict[int, dict[str, dict]]] = {}
    print("scenario           rms    rudder prop   energy  min_b  min_p  settle  zone   "
          "tail_rms_b tail_rev/min_b tail_rms_p")
    for sc in args.scenarios:
        runs[sc] = {}
        for seed in args.seeds:
            res = run_many(sc, ["bompc", "pid"], seed=seed)
            runs[sc][seed] = {k: r.metrics for k, r in res.items()}
        rows = list(runs[sc].values())
        mean = {k: float(np.nanmean([_ratio(r["bompc"], r["pid"], k) for r in rows]))
                for k in ("range_rms_m", "rudder_travel_deg", "prop_travel_rps",
                          "prop_energy_kj")}

        def worst(ctrl: str, key: str, rows: list = rows) -> float:
            vals = [r[ctrl].get(key) for r in rows]
            return max(float(v) if v is not None else float("inf") for v in vals) \
                if key != "range_min_m" else min(float(v) for v in vals)

        def avg(ctrl: str, key: str, rows: list = rows) -> float:
            vals = [r[ctrl].get(key) for r in rows]
            return float(np.mean([float(v) if v is not None else np.nan for v in vals]))

        print(f"{sc:18s} {mean['range_rms_m']:.3f}  {mean['rudder_travel_deg']:.3f}  "
              f"{mean['prop_travel_rps']:.3f}  {mean['prop_energy_kj']:.3f}  "
              f"{worst('bompc', 'range_min_m'):5.0f}  {worst('pid', 'range_min_m'):5.0f}  "
              f"{worst('bompc', 'settle_s'):6.1f}  {avg('bompc', 'in_zone_fraction'):.3f}  "
              f"{avg('bompc', 'tail_range_rms_m'):9.2f}  "
              f"{avg('bompc', 'tail_rudder_reversals_per_min'):9.2f}  "
              f"{avg('pid', 'tail_range_rms_m'):9.2f}", flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(runs, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
