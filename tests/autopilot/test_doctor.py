"""`autopilot doctor`: a boat that passes every check, then one failing check of each kind.

The devices are real ptys behind symlinks with real owners and modes; the logs, parameter
file and sysfs governor files are real files. Two facts stand in for the machine: the user
and group databases (a passwd and a group file, so no user is made on this computer) and
the kernel's clock state (adjtimex cannot be made unsynchronised by a test).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

from autopilot.doctor import Accounts, System, Timex, chrony_source, main, read_timex

SKIPPER = 4242
DIALOUT = 20
SYNCED = Timex(state=0, status=0x2001, maxerror_us=12_000, esterror_us=300)
pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="chowns ptys: needs root")


@dataclass
class Boat:
    root: Path
    config: Path
    ptys: list[str]
    system: System
    min_free_mb: float = 1.0

    def run(self, capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, str]]:
        args = argparse.Namespace(config=str(self.config), user="skipper",
                                  min_free_mb=self.min_free_mb)
        rc = main(args, self.system)
        lines = capsys.readouterr().out.splitlines()
        assert lines[-1].startswith("doctor: ")
        checks = {}
        for line in lines[:-1]:
            verdict, rest = line.split(" ", 1)
            name = rest.split(":", 1)[0]
            assert verdict in ("PASS", "FAIL") and name not in checks, line
            checks[name] = line
        return rc, checks


def _write_accounts(root: Path, in_dialout: bool) -> Accounts:
    (root / "passwd").write_text(f"skipper:x:{SKIPPER}:{SKIPPER}::/nonexistent:/usr/sbin/nologin\n")
    (root / "group").write_text(f"dialout:x:{DIALOUT}:{'skipper' if in_dialout else ''}\n"
                                f"skipper:x:{SKIPPER}:\n")
    return Accounts.from_files(root / "passwd", root / "group")


@pytest.fixture
def boat(tmp_path: Path) -> Iterator[Boat]:
    fds, ptys = [], []
    dev = tmp_path / "dev"
    dev.mkdir()
    for name in ("ttyGNSSbow", "ttyGNSSstern", "ttySTM32"):
        master, slave = os.openpty()
        path = os.ttyname(slave)
        os.chown(path, 0, DIALOUT)
        os.chmod(path, 0o660)
        (dev / name).symlink_to(path)
        fds += [master, slave]
        ptys.append(path)
    logs = tmp_path / "logs"
    logs.mkdir()
    os.chown(logs, SKIPPER, SKIPPER)
    logs.chmod(0o750)
    config = tmp_path / "config.toml"
    config.write_text(f"""
[gnss.bow]
url = "serial:{dev}/ttyGNSSbow:115200"
[gnss.stern]
url = "serial:{dev}/ttyGNSSstern:115200"
[actuators]
url = "serial:{dev}/ttySTM32:115200"
[target]
source = "ais"
url = "udpin:127.0.0.1:10110"
[control]
d1_m = 7.0
d2_m = 3.0
[logging]
dir = "logs"
""")
    (tmp_path / "config.params.json").write_text('{"params": {"TRK_D1": 8.0}}\n')
    for cpu in ("cpu0", "cpu1"):
        gov = tmp_path / "sys/devices/system/cpu" / cpu / "cpufreq/scaling_governor"
        gov.parent.mkdir(parents=True)
        gov.write_text("performance\n")
    system = System(accounts=_write_accounts(tmp_path, True), timex=lambda: SYNCED,
                    clock_source=lambda: None, sysfs=tmp_path / "sys")
    yield Boat(tmp_path, config, ptys, system)
    for fd in fds:
        os.close(fd)


ALL = {"config", "device gnss_bow", "device gnss_stern", "device stm32", "dialout", "clock",
       "logs", "params", "solver", "cpu governor"}


def test_a_ready_boat_passes_every_check(boat: Boat,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    rc, checks = boat.run(capsys)
    assert set(checks) == ALL
    assert [n for n, line in checks.items() if not line.startswith("PASS")] == []
    assert rc == 0
    assert checks["params"].endswith("intact, 1 parameters set")
    assert checks["clock"] == "PASS clock: synchronised (estimated error 0.3 ms, maximum 12.0 ms)"
    assert f"-> {boat.ptys[0]} readable and writable by skipper" in checks["device gnss_bow"]


def _bad_config(b: Boat) -> None:
    b.config.write_text(b.config.read_text().replace("[control]", "[control]\nperiod = 1.0"))


def _unplugged(b: Boat) -> None:
    (b.root / "dev/ttySTM32").unlink()


def _unreadable(b: Boat) -> None:
    os.chmod(b.ptys[0], 0o600)


def _not_in_dialout(b: Boat) -> None:
    b.system = replace(b.system, accounts=_write_accounts(b.root, False))


def _clock_free_running(b: Boat) -> None:
    b.system = replace(b.system, timex=lambda: Timex(5, 0x0040, 16_000_000, 16_000_000))


def _disk_full(b: Boat) -> None:
    b.min_free_mb = 1e12


def _logs_not_writable(b: Boat) -> None:
    os.chown(b.root / "logs", 0, 0)


def _params_corrupt(b: Boat) -> None:
    (b.root / "config.params.json").write_text('{"params": {"TRK_D1": 8.0,')


def _params_out_of_range(b: Boat) -> None:
    (b.root / "config.params.json").write_text('{"params": {"TRK_D1": -5}}')


def _solver_missing(b: Boat) -> None:
    b.config.write_text(b.config.read_text().replace("[control]", '[control]\nsolver = "gurobi"'))


def _powersave(b: Boat) -> None:
    (b.root / "sys/devices/system/cpu/cpu1/cpufreq/scaling_governor").write_text("powersave\n")


CASES: list[tuple[Callable[[Boat], None], set[str], str]] = [
    (_bad_config, {"config"}, "FAIL config: control.period: unknown key"),
    (_unplugged, {"device stm32"}, "missing (plugged in?"),
    (_unreadable, {"device gnss_bow"}, "not readable and writable by skipper (crw------- root:"),
    # out of dialout, the user loses the ports too (they are crw-rw---- root:dialout)
    (_not_in_dialout, {"dialout", "device gnss_bow", "device gnss_stern", "device stm32"},
     "FAIL dialout: user skipper is not in dialout"),
    (_clock_free_running, {"clock"}, "FAIL clock: not synchronised"),
    (_disk_full, {"logs"}, "MB needed"),
    (_logs_not_writable, {"logs"}, "not writable by skipper"),
    (_params_corrupt, {"params"}, "not valid JSON"),
    (_params_out_of_range, {"params"}, "TRK_D1: -5 outside"),
    (_solver_missing, {"config", "solver"}, "FAIL solver: gurobi is not installed"),
    (_powersave, {"cpu governor"}, "FAIL cpu governor: cpu1 powersave"),
]


@pytest.mark.parametrize(("breakage", "failing", "says"), CASES,
                         ids=[c[0].__name__.lstrip("_") for c in CASES])
def test_one_failing_check_of_each_kind(boat: Boat, capsys: pytest.CaptureFixture[str],
                                        breakage: Callable[[Boat], None], failing: set[str],
                                        says: str) -> None:
    breakage(boat)
    rc, checks = boat.run(capsys)
    assert rc == 1
    assert set(checks) == ALL  # every check still ran and printed its one line
    assert {n for n, line in checks.items() if line.startswith("FAIL")} == failing
    assert any(says in checks[n] for n in failing), checks


def test_a_gnss_disciplined_clock_is_named(boat: Boat,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """chrony's tracking line (CSV) names the refclock: PPS from the receivers, stratum 1."""
    line = ("50505300,PPS,1,1765900000.123456789,-0.000000012,-0.000000020,0.000000150,"
            "-2.345,0.001,0.020,0.000000001,0.000010000,16.0,Normal\n")
    assert chrony_source(line) == "source PPS, stratum 1"
    assert chrony_source("506 Cannot talk to daemon\n") is None
    boat.system = replace(boat.system, clock_source=lambda: chrony_source(line))
    rc, checks = boat.run(capsys)
    assert rc == 0
    assert checks["clock"].endswith("; chrony source PPS, stratum 1)")


def test_the_kernel_clock_state_reads() -> None:
    """adjtimex(2) through ctypes answers on this machine with a state the kernel defines."""
    tx = read_timex()
    assert 0 <= tx.state <= 5 and tx.maxerror_us >= 0 and tx.esterror_us >= 0
    assert tx.synchronised == (tx.state != 5 and not tx.status & 0x40)


def test_a_corrupt_parameter_file_is_reported_and_left_as_it_is(
        boat: Boat, capsys: pytest.CaptureFixture[str]) -> None:
    """The doctor only reads: a torn params file stays byte for byte where it is, no backup made."""
    _params_corrupt(boat)
    before = sorted(p.name for p in boat.root.iterdir())
    data = (boat.root / "config.params.json").read_bytes()
    rc, checks = boat.run(capsys)
    assert rc == 1 and checks["params"].startswith("FAIL params:")
    assert (boat.root / "config.params.json").read_bytes() == data
    assert sorted(p.name for p in boat.root.iterdir()) == before
