"""``sitl run``: controller and plant alone on a scenario, metrics out (no daemon).

``add_parser(subparsers)`` registers the subcommand on the ``sitl`` parser; ``run(args)``
executes it and returns the exit code. Bad input is one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from sitl.metrics import METRIC_KEYS

CHOICES = ("bompc", "pid", "both")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``run`` on a subparsers object (from ``ArgumentParser.add_subparsers``)."""
    p = subparsers.add_parser(
        "run", help="controller and plant alone on a scenario (fast evaluation)",
        description="Run a controller in closed loop with the MMG plant on a scenario and "
                    "print the metrics.")
    configure(p)
    return p


def configure(p: argparse.ArgumentParser) -> None:
    """Add the ``run`` options to a parser."""
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--scenario", metavar="NAME|SUITE/NAME|PATH",
                       help="built-in scenario (e.g. paper-square, standard/turn-reversals) "
                            "or a scenario TOML file")
    which.add_argument("--suite", metavar="NAME|DIR",
                       help="every scenario of a built-in suite (standard) or of a folder")
    p.add_argument("--controller", default="bompc", choices=CHOICES,
                   help="which controller (both: BOMPC and PID on the same seed)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="override the scenario's duration (s)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write metrics.json, timeseries.csv and the figures here")
    p.set_defaults(handler=run)


def _table(metrics_by_name: dict[str, dict[str, Any]]) -> str:
    """The metrics as a readable table, one column per controller."""
    names = list(metrics_by_name)
    width = max(len(k) for k in METRIC_KEYS) + 2
    lines = ["metric".ljust(width) + "".join(n.rjust(14) for n in names)]
    for key in METRIC_KEYS:
        cells = []
        for n in names:
            v = metrics_by_name[n].get(key)
            cells.append(("-" if v is None else f"{v:g}").rjust(14))
        lines.append(key.ljust(width) + "".join(cells))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Execute ``sitl run``; 0 on success, 2 on bad input."""
    if getattr(args, "suite", None):
        return _run_suite(args)
    from sitl.evaluate import run_many
    from sitl.scenario import ScenarioError, load_scenario

    names = ["bompc", "pid"] if args.controller == "both" else [args.controller]
    try:
        if args.duration is not None and not args.duration > 0.0:
            raise ValueError(f"--duration: must be > 0, got {args.duration:g}")
        if args.seed is not None and args.seed < 0:
            raise ValueError(f"--seed: must be >= 0, got {args.seed}")
        scenario = load_scenario(args.scenario)
        results = run_many(scenario, names, seed=args.seed, duration_s=args.duration)
    except (ScenarioError, ValueError, OSError) as exc:
        print(f"sitl run: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    metrics = {n: r.metrics for n, r in results.items()}
    if args.out:
        from sitl.plots import write_comparison_folder, write_run_folder

        if len(results) == 1:
            write_run_folder(next(iter(results.values())), args.out)
        else:
            write_comparison_folder(results, args.out)
    if args.json:
        payload: Any = metrics[names[0]] if len(names) == 1 else metrics
        print(json.dumps(payload, indent=2, allow_nan=False))
    else:
        print(f"scenario {scenario.name}, seed {results[names[0]].seed}, "
              f"{results[names[0]].metrics['sim_s']:g} s simulated")
        print(_table(metrics))
        for n, r in results.items():
            for note in r.notes:
                print(f"note ({n}): {note}")
    return 0


def _run_suite(args: argparse.Namespace) -> int:
    """``sitl run --suite``: each scenario in turn, one row per scenario and controller."""
    from sitl.scenario import ScenarioError, suite_scenarios

    try:
        names = suite_scenarios(args.suite)
    except ScenarioError as exc:
        print(f"sitl run: {exc}", file=sys.stderr)
        return 2
    out: dict[str, Any] = {}
    for name in names:
        one = copy.copy(args)
        one.suite, one.scenario, one.json = None, name, True
        label = Path(name).stem
        if args.out:
            one.out = str(Path(args.out) / label)
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            code = run(one)
        if code != 0:
            return code
        payload = json.loads(buf.getvalue())
        out[label] = payload if args.controller == "both" else {args.controller: payload}
    if args.json:
        print(json.dumps(out, indent=2, allow_nan=False))
        return 0
    keys = ("range_rms_m", "range_min_m", "in_zone_fraction", "rudder_travel_deg",
            "prop_travel_rps", "prop_energy_kj", "held_steps")
    width = max(len(k) for k in out) + 2
    print("scenario".ljust(width) + "controller".ljust(12) + "".join(k.rjust(18) for k in keys))
    for label, by_ctrl in out.items():
        for ctrl, m in by_ctrl.items():
            cells = "".join(("-" if m.get(k) is None else f"{m[k]:g}").rjust(18) for k in keys)
            print(label.ljust(width) + ctrl.ljust(12) + cells)
    return 0


class _OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print one line and exit 2 (no usage dump)."""
        print(f"{self.prog}: {message}", file=sys.stderr)
        raise SystemExit(2)


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry (``python -m sitl.run_cli ...``) until sitl/cli.py wires ``run``."""
    parser = _OneLineParser(prog="sitl run")
    configure(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2)
        return int(exc.code) if isinstance(exc.code, int) else 2
    return run(args)


if __name__ == "__main__":
    raise SystemExit(main())
