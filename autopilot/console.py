"""The `autopilot` command as the process's own entry point (console script, `python -m`).

The program is loaded with the garbage collector paused. Importing it (numpy, scipy, numba,
the MAVLink dialect, about a hundred dataclasses of our own) makes a few hundred thousand
objects that live as long as the process, and each collection on the way walks the growing
heap to free nothing. Once every module is in and the arguments are parsed, what is alive
is frozen (``gc.freeze``: later collections skip it; freeing by reference count goes on as
before) and the collector resumes, before the command runs. The daemon freezes once more
when it is built (`autopilot.daemon.freeze_startup_heap`). Measured under valgrind,
`autopilot sim` of 2 s of paper-square, nearly all of it start-up, took 3.94 G
instructions entered straight at `autopilot.cli` (9171fb4) and takes 3.81 G entered here
(3% fewer, the GC pause most of it): a daemon restarted on the boat is back that much
sooner.
"""

from __future__ import annotations

import gc


def _resume_collector() -> None:
    """Freeze what the start-up made and let the collector run again."""
    gc.freeze()
    gc.enable()


def main() -> int:
    """Run the `autopilot` command, its modules loaded with the collector paused."""
    if not gc.isenabled():  # someone paused it already: leave it as found
        from autopilot.cli import main as cli_main

        return cli_main()
    gc.disable()
    try:
        from autopilot.cli import main as cli_main
    except BaseException:
        gc.enable()
        raise
    return cli_main(loaded=_resume_collector)
