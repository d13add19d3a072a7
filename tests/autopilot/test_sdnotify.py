"""Readiness and the watchdog against a real unix datagram socket standing in for systemd's.

systemd hands a Type=notify service $NOTIFY_SOCKET (and $WATCHDOG_USEC when WatchdogSec= is
set) and reads datagrams from it; these tests bind such a socket themselves and read what
the daemon sends: READY=1 only once its serial links (real ptys) are open, WATCHDOG=1 from
every control step, and nothing once the control loop hangs.
"""

from __future__ import annotations

import asyncio
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from autopilot.config import parse_config
from autopilot.daemon import Daemon
from autopilot.sdnotify import Notifier
from autopilot.service import render_unit

DEVICES = ("gnss_bow", "gnss_stern", "stm32")


@pytest.fixture
def notify_socket() -> Iterator[tuple[socket.socket, str]]:
    """A bound AF_UNIX datagram socket as systemd makes one (short path: sun_path ≤ 107)."""
    folder = tempfile.mkdtemp(prefix="sdn", dir="/tmp")
    path = os.path.join(folder, "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    yield sock, path
    sock.close()
    os.unlink(path)
    os.rmdir(folder)


def _recv_all(sock: socket.socket, seconds: float) -> list[tuple[float, str]]:
    """Every datagram that arrives within `seconds`, with its arrival time (monotonic)."""
    out: list[tuple[float, str]] = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        sock.settimeout(left)
        try:
            data = sock.recv(4096)
        except TimeoutError:
            break
        out.append((time.monotonic(), data.decode()))
    return out


def _recv_until(sock: socket.socket, wanted: str, seconds: float) -> list[tuple[float, str]]:
    """Datagrams up to and including the first holding the line `wanted`."""
    out: list[tuple[float, str]] = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        sock.settimeout(left)
        try:
            data = sock.recv(4096).decode()
        except TimeoutError:
            break
        out.append((time.monotonic(), data))
        if wanted in data.splitlines():
            return out
    raise AssertionError(f"no {wanted} within {seconds} s; got {[m for _, m in out]}")


def _config(dev: Path, logs: Path, period_s: float = 0.2, devices: bool = True) -> str:
    def url(name: str) -> str:
        return f"serial:{dev / name}:115200" if devices else ""

    return f"""
[gnss.bow]
url = "{url('gnss_bow')}"
[gnss.stern]
url = "{url('gnss_stern')}"
[actuators]
url = "{url('stm32')}"
[target]
source = "mavlink"
[gcs]
endpoints = ["udpin:127.0.0.1:0"]
tlog = false
[control]
period_s = {period_s}
d1_m = 7.0
d2_m = 3.0
[logging]
dir = "{logs}"
"""


def _plug(dev: Path, name: str) -> int:
    """A pty pair; `dev/name` points at its slave (as udev's by-id links do). Returns the master."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    dev.mkdir(parents=True, exist_ok=True)
    (dev / name).symlink_to(path)
    return master


def test_from_env_reads_socket_watchdog_and_pid() -> None:
    """Abstract sockets, WATCHDOG_USEC, and a WATCHDOG_PID meant for another process."""
    assert Notifier.from_env({}) is None
    n = Notifier.from_env({"NOTIFY_SOCKET": "@sd-test", "WATCHDOG_USEC": "3000000"})
    assert n is not None and n.address == "\0sd-test" and n.watchdog_usec == 3_000_000
    other = Notifier.from_env({"NOTIFY_SOCKET": "/run/x", "WATCHDOG_USEC": "3000000",
                               "WATCHDOG_PID": str(os.getpid() + 1)})
    assert other is not None and other.watchdog_usec is None
    with pytest.raises(ValueError, match="NOTIFY_SOCKET"):
        Notifier("relative/path")


def test_abstract_socket_receives_a_datagram() -> None:
    """The "@name" form reaches a socket bound in the abstract namespace."""
    name = f"autopilot-test-{os.getpid()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        n = Notifier("@" + name, watchdog_usec=1_000_000)
        assert n.watchdog() and n.status("hello")
        sock.settimeout(2.0)
        assert sock.recv(100) == b"WATCHDOG=1"
        assert sock.recv(100) == b"STATUS=hello"
        n.close()


def test_send_failure_is_logged_not_raised(tmp_path: Path) -> None:
    """No listener at the socket (systemd gone): the send fails quietly, the daemon goes on."""
    n = Notifier(str(tmp_path / "nobody-listens"), watchdog_usec=1_000_000)
    assert n.watchdog() is False and n.sent == 0
    n.close()


def test_run_is_ready_after_its_links_and_pets_the_watchdog(
        tmp_path: Path, notify_socket: tuple[socket.socket, str]) -> None:
    """The unit's ExecStart as systemd starts it: READY=1 once the ptys appear, then WATCHDOG=1.

    The devices are plugged in 1.5 s after the control loop runs; READY=1 must not come
    before, and its STATUS names every link up. Stdout carries the events as JSON lines
    (for journald). SIGTERM: STOPPING=1, exit 0.
    """
    sock, path = notify_socket
    dev = tmp_path / "dev"
    cfg = tmp_path / "config.toml"
    cfg.write_text(_config(dev, tmp_path / "logs"))
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="2000000")
    env.pop("JOURNAL_STREAM", None)
    exec_start = next(line for line in render_unit(sys.executable, cfg).splitlines()
                      if line.startswith("ExecStart="))
    proc = subprocess.Popen(  # the command line the systemd unit runs
        shlex.split(exec_start.removeprefix("ExecStart=")), env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    masters: list[int] = []
    try:
        # Running (its control loop pets the watchdog) but with no device yet: not ready.
        early = _recv_until(sock, "WATCHDOG=1", 30.0) + _recv_all(sock, 1.5)
        assert not [m for _, m in early if "READY=1" in m.splitlines()]
        plugged_at = time.monotonic()
        masters = [_plug(dev, name) for name in DEVICES]
        got = _recv_until(sock, "READY=1", 30.0)
        ready_t, ready = got[-1]
        assert ready_t > plugged_at
        status = next(line for line in ready.splitlines() if line.startswith("STATUS="))
        assert status == "STATUS=links up: gnss_bow, gnss_stern, stm32"
        pets = [t for t, m in _recv_all(sock, 1.5) if m == "WATCHDOG=1"]
        assert len(pets) >= 4  # one per 0.2 s control step
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
        for fd in masters:
            os.close(fd)
    assert proc.returncode == 0, err
    assert "STOPPING=1" in [m for _, m in _recv_all(sock, 0.5)]
    events = [json.loads(line) for line in out.splitlines()]  # every stdout line is JSON
    names = [e["event"] for e in events]
    assert "daemon_start" in names and "ready" in names and "safe_state" in names
    assert all("ts" in e and "level" in e for e in events)


def test_a_hung_control_loop_stops_the_watchdog(
        tmp_path: Path, notify_socket: tuple[socket.socket, str]) -> None:
    """WATCHDOG=1 from every control step; none while a step hangs; again once it returns."""
    sock, path = notify_socket
    cfg = parse_config(_config(tmp_path / "dev", tmp_path / "logs", devices=False),
                       tmp_path / "config.toml")
    daemon = Daemon(cfg, console_log=False, notifier=Notifier(path, watchdog_usec=1_000_000))
    stall, entered, release = threading.Event(), threading.Event(), threading.Event()
    step = daemon.core.control_step

    def control_step(now: float) -> object:
        if stall.is_set():
            entered.set()
            release.wait(30.0)  # the step blocks, as a solver stuck in C would: the loop hangs
        return step(now)

    daemon.core.control_step = control_step  # type: ignore[method-assign]
    loop = asyncio.new_event_loop()
    result: list[int] = []
    thread = threading.Thread(
        target=lambda: result.append(loop.run_until_complete(daemon.run(install_signals=False))))
    thread.start()
    try:
        _recv_until(sock, "READY=1", 20.0)
        running = [m for _, m in _recv_all(sock, 1.2)]
        assert running.count("WATCHDOG=1") >= 4
        stall.set()
        assert entered.wait(5.0)
        _recv_all(sock, 0.05)  # what was sent before the step hung
        hung = [m for _, m in _recv_all(sock, 2.0)]  # twice WatchdogSec: systemd would kill
        assert "WATCHDOG=1" not in hung
        stall.clear()
        release.set()
        assert [m for _, m in _recv_all(sock, 1.0)].count("WATCHDOG=1") >= 2  # alive again
    finally:
        release.set()
        loop.call_soon_threadsafe(daemon.request_stop)
        thread.join(30.0)
        loop.close()
    assert result == [0]


def test_ready_without_a_device_names_it_down(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              notify_socket: tuple[socket.socket, str]) -> None:
    """A device that never appears does not fail the start: READY=1 after the wait, naming it."""
    import autopilot.daemon

    monkeypatch.setattr(autopilot.daemon, "READY_WAIT_S", 1.0)
    sock, path = notify_socket
    dev = tmp_path / "dev"
    master = _plug(dev, "stm32")
    cfg = parse_config(_config(dev, tmp_path / "logs"), tmp_path / "config.toml")
    daemon = Daemon(cfg, console_log=False, notifier=Notifier(path))
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=lambda: loop.run_until_complete(
        daemon.run(install_signals=False)))
    started = time.monotonic()
    thread.start()
    try:
        got = _recv_until(sock, "READY=1", 20.0)
        assert got[-1][0] - started >= 1.0
        assert "STATUS=links up: stm32; down: gnss_bow, gnss_stern" in got[-1][1].splitlines()
    finally:
        loop.call_soon_threadsafe(daemon.request_stop)
        thread.join(30.0)
        loop.close()
        os.close(master)


def test_json_lines_carry_the_syslog_priority_when_stdout_is_the_journal() -> None:
    """Under systemd ($JOURNAL_STREAM names stdout) each line is `<prio>{json}`; else JSON."""
    code = ("import logging; from autopilot import eventlog as e; "
            "e.configure(None, 'info', console_format='json'); "
            "log = e.get_logger('t'); log.info('one', k=1); log.error('two')")
    read, write = os.pipe()
    st = os.fstat(write)
    for env_value, prefixes in ((f"{st.st_dev}:{st.st_ino}", ("<6>", "<3>")), ("", ("", ""))):
        env = dict(os.environ, JOURNAL_STREAM=env_value)
        r, w = os.pipe() if not env_value else (read, write)
        proc = subprocess.run([sys.executable, "-c", code], env=env, stdout=w, check=True,
                              timeout=60)
        os.close(w)
        with os.fdopen(r) as f:
            lines = f.read().splitlines()
        assert proc.returncode == 0 and len(lines) == 2
        for line, prefix, event in zip(lines, prefixes, ("one", "two"), strict=True):
            assert line.startswith(prefix + "{")
            assert json.loads(line.removeprefix(prefix))["event"] == event
