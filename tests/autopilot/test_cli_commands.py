"""`autopilot COMMAND` loads the module of that command alone, and parses as before."""

from __future__ import annotations

import contextlib
import io
import subprocess

import pytest

from autopilot.cli import COMMANDS, _command, build_parser
from tests.helpers.paths import BIN


def _help(parser_only: str | None, name: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        build_parser(only=parser_only).parse_args([name, "--help"])
    return out.getvalue()


@pytest.mark.parametrize("name", [n for n, _ in COMMANDS])
def test_a_command_parsed_alone_takes_the_arguments_of_the_full_parser(name: str) -> None:
    assert _help(name, name) == _help(None, name)


def test_the_command_is_the_first_word_that_is_not_an_option() -> None:
    assert _command(["sim", "--scenario", "paper-square"]) == "sim"
    assert _command(["--version"]) is None
    assert _command(["health", "--config", "c.toml"]) == "health"
    assert _command(["simulate"]) is None  # not a command: everything loads, argparse says so


def test_the_simulator_command_does_not_load_the_boat_only_modules() -> None:
    """`autopilot sim` parses without importing the systemd, serial-port and doctor
    commands, nor pyserial (its links are memory pipes)."""
    code = ("import sys; from autopilot.cli import _command, build_parser; "
            "argv = ['sim', '--scenario', 'paper-square']; "
            "build_parser(only=_command(argv)).parse_args(argv); import autopilot.sim; "
            "print(' '.join(m for m in ('autopilot.service', 'autopilot.devices', "
            "'autopilot.doctor', 'autopilot.params_cli', 'serial') if m in sys.modules))")
    out = subprocess.run([str(BIN / "python"), "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == ""
