"""The ``sitl`` command: subcommand groups registered one function each.

``main(argv) -> int``; bad input prints one line on stderr and returns 2. A teammate adds a
group by writing ``register_X(subparsers)`` that sets ``handler`` on its parser and adding it
to ``GROUPS``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

__all__ = ["GROUPS", "UsageError", "main"]

Handler = Callable[[argparse.Namespace], int]


class UsageError(Exception):
    """Bad command-line input; main() prints it as one line and returns 2."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors become UsageError instead of a usage dump and exit."""

    def error(self, message: str) -> NoReturn:
        """Raise instead of printing usage and exiting."""
        raise UsageError(f"{self.prog}: {message}")


# ------------------------------------------------------------------------------------------
def _finite(text: str) -> float:
    """argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def _positive(text: str) -> float:
    """argparse type: a finite float > 0."""
    value = _finite(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _print_result(data: dict[str, Any], as_json: bool) -> None:
    """Print a flat result as JSON or as aligned 'key value' lines."""
    if as_json:
        print(json.dumps(data, indent=2))
        return
    width = max(len(k) for k in data)
    for key, value in data.items():
        shown = f"{value:.4g}" if isinstance(value, float) else value
        print(f"{key:<{width}}  {shown}")


def _out_dir(path: str | None) -> Path | None:
    """Create --out DIR if given."""
    if path is None:
        return None
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    return out


# ------------------------------------------------------------------------------------------
def _turning(args: argparse.Namespace) -> int:
    """sitl manoeuvre turning-circle."""
    from mpc.vessel import load_vessel
    from sitl.manoeuvre import plot_turning, turning_circle

    vessel = load_vessel(args.vessel)
    result = turning_circle(vessel, rudder_deg=args.rudder, speed_mps=args.speed,
                            n_rps=args.rps)
    keys = ("lpp_m", "approach_speed_mps", "advance_m", "transfer_m", "tactical_diameter_m",
            "steady_diameter_m", "steady_speed_mps", "time_to_90_s")
    full = result.to_dict()
    data: dict[str, Any] = {k: full[k] for k in keys}
    data.update(vessel=vessel.name, rudder_deg=result.rudder_deg,
                approach_n_rps=result.approach_n_rps)
    out = _out_dir(args.out)
    if out is not None:
        side = "stbd" if result.rudder_deg > 0 else "port"
        png = plot_turning(result, out / f"{vessel.name}_turning_{abs(result.rudder_deg):g}"
                                          f"_{side}.png")
        data["plot"] = str(png)
    _print_result(data, args.json)
    return 0


def _zigzag(args: argparse.Namespace) -> int:
    """sitl manoeuvre zigzag."""
    from mpc.vessel import load_vessel
    from sitl.manoeuvre import plot_zigzag, zigzag

    vessel = load_vessel(args.vessel)
    result = zigzag(vessel, args.angle, heading_deg=args.heading, speed_mps=args.speed,
                    first=args.first, n_rps=args.rps)
    data: dict[str, Any] = {
        "overshoot1_deg": result.overshoot1_deg,
        "overshoot2_deg": result.overshoot2_deg,
        "period_s": result.period_s,
        "vessel": vessel.name,
        "rudder_deg": result.rudder_deg,
        "heading_deg": result.heading_deg,
        "first": result.first,
        "approach_speed_mps": result.approach_speed_mps,
        "approach_n_rps": result.approach_n_rps,
    }
    out = _out_dir(args.out)
    if out is not None:
        png = plot_zigzag(result, out / f"{vessel.name}_zigzag_{result.rudder_deg:g}_"
                                        f"{result.heading_deg:g}_{result.first}.png")
        data["plot"] = str(png)
    _print_result(data, args.json)
    return 0


def register_manoeuvre(sub: Any) -> None:
    """``sitl manoeuvre turning-circle|zigzag``: standard manoeuvres of a vessel file."""
    p = sub.add_parser("manoeuvre", help="standard manoeuvres of a vessel file")
    msub = p.add_subparsers(dest="manoeuvre", required=True, parser_class=_Parser)
    t = msub.add_parser("turning-circle", help="turning circle (negative --rudder = port)")
    t.add_argument("--vessel", required=True, help="vessel name or TOML path")
    t.add_argument("--rudder", type=_finite, default=35.0, help="rudder angle, deg (35)")
    t.add_argument("--speed", type=_positive, default=None,
                   help="approach speed, m/s (default: the vessel's service speed)")
    t.add_argument("--rps", type=_positive, default=None,
                   help="propeller rev/s held (default: the rev/s that holds the approach speed)")
    t.add_argument("--json", action="store_true", help="print JSON")
    t.add_argument("--out", default=None, help="directory for a PNG of track and time series")
    t.set_defaults(handler=_turning)
    z = msub.add_parser("zigzag", help="zig-zag: rudder reversed at heading +/- angle")
    z.add_argument("--vessel", required=True, help="vessel name or TOML path")
    z.add_argument("--angle", type=_positive, required=True, help="rudder angle, deg")
    z.add_argument("--heading", type=_positive, default=None,
                   help="heading change that reverses the rudder, deg (default: --angle)")
    z.add_argument("--speed", type=_positive, default=None, help="approach speed, m/s")
    z.add_argument("--rps", type=_positive, default=None,
                   help="propeller rev/s held (default: the rev/s that holds the approach speed)")
    z.add_argument("--first", choices=("starboard", "port"), default="starboard",
                   help="side of the first rudder order")
    z.add_argument("--json", action="store_true", help="print JSON")
    z.add_argument("--out", default=None, help="directory for a PNG of track and time series")
    z.set_defaults(handler=_zigzag)


# ------------------------------------------------------------------------------------------
def _estimate(args: argparse.Namespace) -> int:
    """sitl vessel estimate."""
    from mpc.estimate import HullParticulars, estimate_vessel, write_vessel_file

    out = Path(args.out)
    name = args.name or out.stem
    optional = {
        "displacement_m3": args.displacement, "prop_diameter_m": args.prop_diameter,
        "rudder_area_m2": args.rudder_area, "rudder_span_m": args.rudder_span,
        "depth_m": args.depth, "superstructure_height_m": args.superstructure_height,
        "n_max_rps": args.n_max, "n_rate_max_rps_s": args.n_rate,
    }
    try:
        particulars = HullParticulars(
            name=name, lpp_m=args.lpp, beam_m=args.beam, draft_m=args.draft, cb=args.cb,
            service_speed_mps=args.speed, x_g_m=args.xg, kzz_over_lpp=args.kzz,
            rho_kg_m3=args.rho, n_propellers=args.propellers, pitch_ratio=args.pitch_ratio,
            blade_area_ratio=args.blade_area_ratio, n_blades=args.blades, x_p_nd=args.x_p,
            n_rudders=args.rudders, rudder_max_deg=args.rudder_max,
            rudder_rate_max_deg_s=args.rudder_rate, n_max_margin=args.n_max_margin,
            prop_time_constant_s=args.prop_time_constant, description=args.description,
            **{k: v for k, v in optional.items() if v is not None},
        )
    except ValueError as exc:
        raise UsageError(f"sitl vessel estimate: {exc}") from None
    vessel = estimate_vessel(particulars)
    if out.parent and not out.parent.exists():
        raise UsageError(f"sitl vessel estimate: --out: directory {out.parent} does not exist")
    write_vessel_file(vessel, out)
    print(f"wrote {out} ({vessel.name}: n_max {vessel.n_max_rps:g} rev/s, "
          f"service {vessel.service_speed_mps:g} m/s)")
    return 0


def _list(_args: argparse.Namespace) -> int:
    """sitl vessel list."""
    from mpc.vessel import list_vessels

    for name in list_vessels():
        print(name)
    return 0


def register_vessel(sub: Any) -> None:
    """``sitl vessel estimate|list``: vessel files."""
    p = sub.add_parser("vessel", help="vessel files")
    vsub = p.add_subparsers(dest="vessel_cmd", required=True, parser_class=_Parser)
    ls = vsub.add_parser("list", help="vessel files shipped with the package")
    ls.set_defaults(handler=_list)
    e = vsub.add_parser("estimate", help="estimate an MMG vessel file from particulars")
    e.add_argument("--lpp", type=_positive, required=True, help="length between pp, m")
    e.add_argument("--beam", type=_positive, required=True, help="beam, m")
    e.add_argument("--draft", type=_positive, required=True, help="draft, m")
    e.add_argument("--cb", type=_positive, required=True, help="block coefficient")
    e.add_argument("--speed", type=_positive, required=True, help="service speed, m/s")
    e.add_argument("--out", required=True, help="vessel TOML file to write")
    e.add_argument("--name", default=None, help="vessel name (default: --out file stem)")
    e.add_argument("--description", default="", help="one-line description")
    e.add_argument("--displacement", type=_positive, default=None, help="volume, m^3")
    e.add_argument("--xg", type=_finite, default=0.0, help="LCG ahead of midship, m")
    e.add_argument("--kzz", type=_positive, default=0.25, help="yaw gyradius / Lpp")
    e.add_argument("--rho", type=_positive, default=1025.0, help="water density, kg/m^3")
    e.add_argument("--propellers", type=int, default=1, help="number of propellers")
    e.add_argument("--prop-diameter", type=_positive, default=None, help="propeller D, m")
    e.add_argument("--pitch-ratio", type=_positive, default=0.8, help="B-series P/D")
    e.add_argument("--blade-area-ratio", type=_positive, default=0.55, help="B-series AE/A0")
    e.add_argument("--blades", type=int, default=4, help="B-series blade number")
    e.add_argument("--x-p", type=_finite, default=-0.5, help="propeller position x'_P")
    e.add_argument("--rudders", type=int, default=1, help="number of rudders")
    e.add_argument("--rudder-area", type=_positive, default=None, help="area per rudder, m^2")
    e.add_argument("--rudder-span", type=_positive, default=None, help="rudder span, m")
    e.add_argument("--rudder-max", type=_positive, default=35.0, help="rudder limit, deg")
    e.add_argument("--rudder-rate", type=_positive, default=2.32, help="rudder rate, deg/s")
    e.add_argument("--n-max", type=_positive, default=None, help="max rev/s")
    e.add_argument("--n-max-margin", type=_positive, default=1.3,
                   help="n_max as a multiple of the service rev/s (when --n-max is not given)")
    e.add_argument("--n-rate", type=_positive, default=None, help="max rev/s per second")
    e.add_argument("--prop-time-constant", type=_finite, default=0.0, help="drive lag, s")
    e.add_argument("--depth", type=_positive, default=None, help="moulded depth, m")
    e.add_argument("--superstructure-height", type=_positive, default=None,
                   help="superstructure height above deck, m")
    e.set_defaults(handler=_estimate)


# ------------------------------------------------------------------------------------------

def register_run(sub: Any) -> None:
    """``sitl run``: controller and plant without the daemon (sitl/run_cli.py)."""
    from sitl import run_cli

    p = run_cli.add_parser(sub)
    p.set_defaults(handler=run_cli.run)


def register_serve(sub: Any) -> None:
    """``sitl serve``: the simulator alone, as the boat's hardware on ptys, in real time."""
    from sitl import serve

    p = sub.add_parser(
        "serve", help="the simulator as the boat's hardware on serial ptys (real time)",
        description="Run the plant, GNSS receivers, STM32 board and target on ptys for "
                    "`autopilot run --config sitl/configs/sim.toml`.")
    serve.configure(p)


def register_campaign(sub: Any) -> None:
    """``sitl campaign``: many runs on Dask, resumable, with a report (sitl/campaign_cli.py)."""
    from sitl import campaign_cli

    campaign_cli.add_parser(sub)


GROUPS: list[Callable[[Any], None]] = [register_manoeuvre, register_vessel, register_run,
                                       register_serve, register_campaign]


def build_parser() -> argparse.ArgumentParser:
    """The full ``sitl`` parser with every registered group."""
    parser = _Parser(prog="sitl", description="software-in-the-loop tools")
    sub = parser.add_subparsers(dest="group", required=True, parser_class=_Parser)
    for register in GROUPS:
        register(sub)
    return parser


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """One BLAS/OpenMP thread for the libraries this process loads from now on, as the
    daemon runs (autopilot.daemon.limit_blas_threads), unless the user set a number.

    The evaluator's matrices are tiny: a second OpenBLAS thread only spins. `sitl run
    --scenario paper-square` took 1.73 s of CPU for 1.51 s wall with one thread a core,
    1.42 s for the same wall with one (medians of 5 alternated pairs). Set as variables
    before numpy loads, so that every copy of OpenBLAS (numpy's, scipy's) starts with it;
    campaign workers inherit it (dask's nanny sets the same for its workers)."""
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sitl command line; return the exit status (2 on bad input)."""
    one_blas_thread()
    from mpc.integrate import IntegrationStepError
    from mpc.vessel import VesselFileError
    from sitl.manoeuvre import ManoeuvreError

    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra and not getattr(args, "accepts_extra", False):
            raise UsageError(f"sitl: unrecognized arguments: {' '.join(extra)}")
        args.extra = extra
        handler: Handler = args.handler
        return handler(args)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (VesselFileError, ManoeuvreError, IntegrationStepError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if isinstance(exc.code, int | None) else 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
