"""`autopilot sim` freezes its start-up heap in a process of one run, and not in a suite
nor when called from inside another program.

Frozen objects are never collected, so a process that runs many daemons one after another
(a suite) must not freeze: each run's leftovers would stay for the process's lifetime. Each
case runs in a fresh interpreter, since freezing would also hold this test process's heap.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

_PROBE = textwrap.dedent("""
    import gc, sys
    from autopilot.cli import main
    if sys.argv[1] == "--in-process":  # a library call: the arguments given
        rc = main(sys.argv[2:])
    else:  # the process's entry point, as the console script calls it
        sys.argv = ["autopilot", *sys.argv[1:]]
        rc = main()
    print(rc, gc.get_freeze_count())
""")


def _run(tmp_path: Path, *args: str, in_process: bool = False) -> tuple[int, int]:
    lead = ["--in-process"] if in_process else []
    out = subprocess.run([sys.executable, "-c", _PROBE, *lead, "sim", *args, "--duration", "3",
                          "--no-plots", "--json", "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=300, check=True)
    rc, frozen = out.stdout.split()[-2:]
    return int(rc), int(frozen)


def test_one_run_freezes_the_heap_built_before_the_loop(tmp_path: Path) -> None:
    rc, frozen = _run(tmp_path, "--scenario", "paper-square")
    assert rc == 0
    assert frozen > 50_000  # the libraries' heap: numpy, scipy, numba, pymavlink


def test_a_suite_freezes_nothing(tmp_path: Path) -> None:
    rc, frozen = _run(tmp_path, "--suite", "standard")
    assert rc == 0
    assert frozen == 0


def test_a_call_from_inside_another_program_freezes_nothing(tmp_path: Path) -> None:
    rc, frozen = _run(tmp_path, "--scenario", "paper-square", in_process=True)
    assert rc == 0
    assert frozen == 0


_CONSOLE_PROBE = textwrap.dedent("""
    import gc, sys
    import autopilot.params_cli
    def handler(args):  # what the command sees of the collector when it starts
        print(gc.isenabled(), gc.get_freeze_count())
        return 0
    autopilot.params_cli.main = handler
    if sys.argv[1] == "--paused":
        gc.disable()
    sys.argv = ["autopilot", "params"]
    from autopilot.console import main
    sys.exit(main())
""")


def _console(*lead: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", _CONSOLE_PROBE, *lead, "-"],
                         capture_output=True, text=True, timeout=120, check=True)
    enabled, frozen = out.stdout.split()
    return enabled, int(frozen)


def test_the_console_entry_runs_the_command_with_the_collector_on() -> None:
    """The modules load with the collector paused; the command runs with it on, and what
    the loading made (the libraries, the dialect) frozen out of its way."""
    enabled, frozen = _console()
    assert enabled == "True"
    assert frozen > 50_000


def test_the_console_entry_leaves_a_paused_collector_paused() -> None:
    enabled, frozen = _console("--paused")
    assert (enabled, frozen) == ("False", 0)
