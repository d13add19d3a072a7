"""The `autopilot` command: run the daemon, simulate, check the config, list parameters."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from autopilot import __version__
from autopilot.config import ConfigError, config_warnings, load_config

Handler = Callable[[argparse.Namespace], int]


def _config_check(args: argparse.Namespace) -> int:
    """Validate a config file: one 'config OK' line, or one line per problem and exit 2.

    Devices absent right now are a warning line each (they may be plugged in later).
    """
    try:
        cfg = load_config(args.path)
    except ConfigError as exc:
        for line in exc.problems:
            print(f"{args.path}: {line}" if not line.startswith(str(args.path)) else line,
                  file=sys.stderr)
        return 2
    for line in config_warnings(cfg):
        print(f"{args.path}: warning: {line}", file=sys.stderr)
    print("config OK")
    return 0


def _health(args: argparse.Namespace) -> int:
    from autopilot.daemon import health_main

    return health_main(args)


COMMANDS = (
    ("run", "run the daemon (on the boat, or against `sitl serve`)"),
    ("sim", "run the daemon and the simulator in one virtual-time loop"),
    ("bench", "controller step timing"),
    ("params", "list every parameter with unit, range and default"),
    ("service", "install the daemon as a systemd service on the boat's computer"),
    ("devices", "serial ports, their USB ids, and the configured device each one is"),
    ("doctor", "check what stops the boat from working, one line per check"),
)
"""The subcommands whose modules add their own arguments (``_register``)."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every subcommand.

    ``only``: import the module of that one of ``COMMANDS`` alone; the others are listed
    (with their help) but not loaded, so `autopilot sim` does not import the systemd,
    serial-port and doctor modules. ``main`` passes the command it was given."""
    parser = argparse.ArgumentParser(
        prog="autopilot",
        description="Distance-keeping tracking autopilot (BOMPC) for a vessel.",
    )
    parser.add_argument("--version", action="version", version=f"autopilot {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    config = sub.add_parser("config", help="configuration tools")
    config_sub = config.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    check = config_sub.add_parser("check", help="validate a config file")
    check.add_argument("path", nargs="?", default="config.toml")
    check.set_defaults(handler=_config_check)

    health = sub.add_parser("health", help="exit 0 while the running daemon is healthy")
    health.add_argument("--config", default="config.toml")
    health.add_argument("--max-age", type=float, default=5.0,
                        help="seconds the status file may be old")
    health.set_defaults(handler=_health)

    for name, helptext in COMMANDS:
        command = sub.add_parser(name, help=helptext)
        if only is None or only == name:
            _register(name, command)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option: the top-level
    parser has no option that takes a value), or None if it names none: then every module
    is loaded, for argparse's own message."""
    first = next((a for a in argv if not a.startswith("-")), None)
    known = {"config", "health", *(name for name, _ in COMMANDS)}
    return first if first in known else None


def _register(name: str, parser: argparse.ArgumentParser) -> None:
    """Let the module that implements a subcommand add its arguments and handler."""
    import importlib

    module_name = {"run": "autopilot.daemon", "sim": "autopilot.sim", "bench": "autopilot.bench",
                   "params": "autopilot.params_cli", "service": "autopilot.service",
                   "devices": "autopilot.devices", "doctor": "autopilot.doctor"}[name]
    module = importlib.import_module(module_name)
    module.add_arguments(parser)
    parser.set_defaults(handler=module.main)


def main(argv: Sequence[str] | None = None, *,
         loaded: Callable[[], None] | None = None) -> int:
    """Parse the command line (``argv``, or the process's own) and run the command.

    ``loaded`` is called once every subcommand's module is imported and the arguments are
    parsed, before the command runs (`autopilot.console` resumes the garbage collector).
    """
    words = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(only=_command(words))
    args = parser.parse_args(words)
    if loaded is not None:
        loaded()
    # Called as the process's entry point (the console script and `python -m autopilot`,
    # through autopilot.console, or `python -m autopilot.cli`):
    # the process is this command's alone, so a daemon it runs may freeze the heap
    # (autopilot.daemon.freeze_startup_heap). Called with arguments, it is a library call
    # inside someone else's process (a test), which must keep its heap collectable.
    args.process_entry = argv is None
    handler: Handler = args.handler
    try:
        return handler(args)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `autopilot params | head`: the reader left; not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
