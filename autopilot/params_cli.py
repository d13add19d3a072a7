"""`autopilot params`: every parameter with unit, range, default and description."""

from __future__ import annotations

import argparse
import sys

from autopilot.config import ConfigError, load_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `autopilot params`."""
    parser.add_argument("--config", default=None,
                        help="also show the values this config and its params file set")


def main(args: argparse.Namespace) -> int:
    """Print the parameter table."""
    from autopilot.daemon import param_defaults
    from autopilot.params import ParamStore

    if args.config is None:
        print(ParamStore().format_table())
        return 0
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        return 2
    store = ParamStore(defaults=param_defaults(cfg), path=cfg.params_file, move_aside=False)
    for problem in store.load_problems:
        print(f"{cfg.params_file}: {problem}", file=sys.stderr)
    print(store.format_table())
    return 0
