"""BOMPC against the PID on paper-square over several seeds: the #4 ratios per seed.

The acceptance (tests/mpc/test_bompc.py) is on the scenario's own seed; this shows how far the
ratios move when the sensor noise does. Each line: BOMPC's range RMS, rudder travel and
propeller travel as fractions of the PID's on the same seed (bounds: ≤ 1, ≤ 0.7, ≤ 0.7),
and BOMPC's settling time (bound ≤ 74 s) and in-zone share (≥ 0.99).

Run: .venv/bin/python benchmarks/seeds.py [--scenario NAME] [--seeds 1 2 3 4]
"""

from __future__ import annotations

import argparse

from sitl.evaluate import run_many


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-square")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    args = ap.parse_args(argv)
    print(f"{args.scenario}: BOMPC / PID per seed")
    print("seed  rms    rudder  prop   settle_s  in_zone")
    for seed in args.seeds:
        runs = run_many(args.scenario, ["bompc", "pid"], seed=seed)
        b, p = runs["bompc"].metrics, runs["pid"].metrics
        ratios = [b[k] / p[k] if p[k] else float("nan")
                  for k in ("range_rms_m", "rudder_travel_deg", "prop_travel_rps")]
        print(f"{seed:4d}  {ratios[0]:.3f}  {ratios[1]:.3f}   {ratios[2]:.3f}  "
              f"{b['settle_s']:8.1f}  {b['in_zone_fraction']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
