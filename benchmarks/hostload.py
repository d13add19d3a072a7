"""How much of the CPU this box wanted its host did not give it: the steal share.

On a shared virtual machine the hypervisor runs other guests on our cores; the time a vCPU
wanted to run and was not let is *steal* (the eighth number of /proc/stat's ``cpu`` line,
man 5 proc). A wall-time benchmark pays it in full. The yardstick (a 30 ms sample, median
of 7) scales away a core that is slower all through a run, but not steal that comes and
goes within it (nor a core whose speed flips within it: docs/sitl.md, "Measuring on a box
that flips between two speeds"), so a timing is only worth its quiet-equivalent when the
steal share over the run is small and the readings agree. The benchmarks print it next to
every verdict.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

PROC_STAT = Path("/proc/stat")


@dataclass(frozen=True)
class CpuTicks:
    """The whole box's ``cpu`` line of /proc/stat: ticks busy (user, nice, system, irq,
    softirq), stolen and idle (idle, iowait), since boot."""

    busy: int
    steal: int
    idle: int


def cpu_ticks(path: Path = PROC_STAT) -> CpuTicks | None:
    """The box's CPU ticks now, or None where /proc/stat is absent or has no steal field."""
    try:
        first = path.read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if len(first) < 9 or first[0] != "cpu":
        return None
    user, nice, system, idle, iowait, irq, softirq, steal = (int(v) for v in first[1:9])
    return CpuTicks(busy=user + nice + system + irq + softirq, steal=steal,
                    idle=idle + iowait)


def steal_share(before: CpuTicks | None, after: CpuTicks | None) -> float | None:
    """Of the CPU time the box wanted between two readings, the share the host stole:
    steal / (busy + steal). None without readings or with nothing wanted."""
    if before is None or after is None:
        return None
    busy, steal = after.busy - before.busy, after.steal - before.steal
    if busy + steal <= 0:
        return None
    return steal / (busy + steal)


def describe(share: float | None) -> str:
    """One line for a benchmark's output."""
    if share is None:
        return "steal: not measured (no /proc/stat)"
    return f"steal: {share:.1%} of the CPU time wanted during the series"
