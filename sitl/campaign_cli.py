"""``sitl campaign SPEC.toml`` and ``sitl campaign report RESULTS`` (sitl/campaign.py).

Bad input is one line on stderr and exit status 2; an interrupted campaign (Ctrl-C) keeps
every finished cell and exits 130; a campaign with failed cells exits 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:
        print(f"{self.prog}: {message}", file=sys.stderr)
        raise SystemExit(2)


def _run_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sitl campaign", description="Run a campaign spec on Dask (resumable).")
    p.add_argument("spec", metavar="SPEC.toml", help="the campaign spec")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="results folder (default runs/campaign-<spec name>); rerun to resume")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster: worker processes (default: the CPU count)")
    p.add_argument("--retry-failed", action="store_true",
                   help="run the cells that failed before again")
    return p


def _report_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sitl campaign report",
                description="BOMPC/PID ratios, Pareto plots and bound checks of a campaign.")
    p.add_argument("results", metavar="RESULTS", help="a results folder or a Parquet file")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="where report.md and the plots go (default RESULTS/report)")
    return p


def add_parser(sub: Any) -> None:
    """Register ``campaign`` on the ``sitl`` parser."""
    p = sub.add_parser("campaign", help="scenarios x seeds x controllers x parameters on Dask",
                       description="sitl campaign SPEC.toml [--out DIR] [--scheduler ADDR] "
                                   "[--workers N] | sitl campaign report RESULTS [--out DIR]",
                       add_help=False)
    p.add_argument("argv", nargs=argparse.REMAINDER)
    # A leading option (``sitl campaign -h``) is not taken by REMAINDER: it comes as extra.
    p.set_defaults(handler=handle, accepts_extra=True)


def handle(args: argparse.Namespace) -> int:
    """Dispatch to run or report."""
    argv = list(getattr(args, "extra", [])) + list(args.argv)
    for module in ("distributed", "pyarrow", "tqdm"):
        try:
            __import__(module)
        except ImportError:
            print(f"sitl campaign: needs {module}: pip install 'bompc-autopilot[campaign]'",
                  file=sys.stderr)
            return 2
    try:
        if argv and argv[0] == "report":
            return _report(_report_parser().parse_args(argv[1:]))
        if not argv or argv[0] in ("-h", "--help"):
            _run_parser().print_help()
            print("\n  or: sitl campaign report RESULTS [--out DIR]")
            return 0 if argv else 2
        return _run(_run_parser().parse_args(argv))
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2


def _run(args: argparse.Namespace) -> int:
    from sitl.campaign import CampaignError, load_spec, run_campaign

    if args.workers is not None and args.workers < 1:
        print("sitl campaign: --workers: must be >= 1", file=sys.stderr)
        return 2
    if args.scheduler is not None and args.workers is not None:
        print("sitl campaign: --workers is for the local cluster; not with --scheduler",
              file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec)
        out = Path(args.out) if args.out else Path("runs") / f"campaign-{spec.name}"
        outcome = run_campaign(spec, out, scheduler=args.scheduler, workers=args.workers,
                               retry_failed=args.retry_failed)
    except CampaignError as exc:  # "campaign SPEC: key: rule"
        print(f"sitl {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except OSError as exc:  # cannot reach the scheduler, cannot write the folder
        print(f"sitl campaign: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sitl campaign: interrupted; the finished cells are kept, run again to go on",
              file=sys.stderr)
        return 130
    print(f"campaign {spec.name}: ran {outcome.ran} cells in {outcome.wall_s:.1f} s "
          f"({outcome.failed} failed); {outcome.total} in all")
    if outcome.results is not None:
        print(f"results: {outcome.results}")
    return 1 if outcome.failed else 0


def _report(args: argparse.Namespace) -> int:
    from sitl.campaign import CampaignError
    from sitl.campaign_report import write_report

    try:
        md, text = write_report(args.results, args.out)
    except CampaignError as exc:
        print(f"sitl campaign report: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    print(text)
    print(f"report: {md}")
    return 0
