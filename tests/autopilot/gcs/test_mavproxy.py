"""MAVProxy (a real ground station) against the link: connect, parameters, modes by name, arm."""

from __future__ import annotations

import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.helpers.gcs import LinkThread
from tests.helpers.paths import free_udp_port

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
MODULES = "link,signing,log,ftp,param,arm,mode,cmdlong,misc,wp,fence,adsb"

pytestmark = pytest.mark.skipif(not MAVPROXY.exists(),
                                reason="MAVProxy not installed (pip install MAVProxy)")


class MavProxy:
    """A MAVProxy process driven through its stdin, its output read line by line."""

    def __init__(self, port: int, cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), "--master", f"udpin:127.0.0.1:{port}",
             "--no-state", f"--default-modules={MODULES}"],
            cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.transcript: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def send(self, command: str) -> None:
        """Type one command."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 15.0) -> str:
        """The first output line matching `pattern` within `timeout`, else fail."""
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.transcript.append(line)
            if rx.search(line):
                return line
        raise AssertionError(f"MAVProxy never printed /{pattern}/:\n" + "\n".join(
            self.transcript[-40:]))

    def close(self) -> None:
        """Stop the process."""
        self.proc.kill()
        self.proc.wait(10)


@pytest.fixture
def mavproxy(tmp_path: Path) -> Iterator[tuple[LinkThread, MavProxy]]:
    """A link sending (udpout) to a MAVProxy listening on a free UDP port."""
    port = free_udp_port()
    proxy = MavProxy(port, tmp_path)
    try:
        with LinkThread(endpoints=[f"udpout:127.0.0.1:{port}"]) as server:
            yield server, proxy
    finally:
        proxy.close()


def test_mavproxy_connects_reads_parameters_switches_modes_and_arms(
        mavproxy: tuple[LinkThread, MavProxy]) -> None:
    """MAVProxy sees the boat, names its mode, downloads and sets parameters, changes mode, arms."""
    server, mp = mavproxy
    mp.expect(r"online system 1")
    mp.expect(r"Mode HOLD")
    mp.send("param fetch")
    mp.expect(rf"Received {len(server.params)} parameters")
    mp.send("param show TRK_D1")
    mp.expect(r"TRK_D1\s+500")
    mp.send("param set TRK_D1 450")  # queued by MAVProxy, sent from its idle loop
    deadline = time.monotonic() + 10.0
    while server.call(lambda: server.params.get("TRK_D1")) != 450.0:
        assert time.monotonic() < deadline, "MAVProxy's PARAM_SET never arrived"
        time.sleep(0.1)
    mp.send("param show TRK_D1")
    mp.expect(r"TRK_D1\s+450")
    mp.send("mode FOLLOW")
    mp.expect(r"Mode FOLLOW")
    mp.send("arm throttle")
    mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
    mp.expect(r"ARMED")
    assert server.vehicle.armed
    mp.send("status GLOBAL_POSITION_INT")
    mp.expect(r"GLOBAL_POSITION_INT \{.*lat : 634400000")
    mp.send("mode HOLD")
    mp.expect(r"Mode HOLD")
    assert not any("fence breach" in line for line in mp.transcript)


def test_mavproxy_shows_arming_refusals(mavproxy: tuple[LinkThread, MavProxy]) -> None:
    """A refused arm shows MAVProxy the FAILED ack and the PreArm reason."""
    server, mp = mavproxy
    server.vehicle.has_fix = False
    mp.expect(r"online system 1")
    mp.send("arm throttle")
    mp.expect(r"PreArm: no GNSS fix")
    mp.expect(r"COMPONENT_ARM_DISARM: FAILED")
    assert not server.vehicle.armed


def test_mavproxy_shows_and_sets_integer_parameters(
        mavproxy: tuple[LinkThread, MavProxy]) -> None:
    """MAVProxy (which C-casts, as ArduPilot does) shows MPC_NP as 10 and sets it to 12 cleanly."""
    server, mp = mavproxy
    mp.expect(r"online system 1")
    mp.send("param fetch")
    mp.expect(rf"Received {len(server.params)} parameters")
    mp.send("param show MPC_NP")
    assert re.search(r"MPC_NP\s+10(\.0)?\b", mp.expect(r"MPC_NP\s"))
    mp.send("param set MPC_NP 12")
    deadline = time.monotonic() + 10.0
    while server.call(lambda: server.params.get("MPC_NP")) != 12:
        assert time.monotonic() < deadline, "MAVProxy's PARAM_SET never arrived"
        time.sleep(0.1)
    mp.send("param show FOLL_SYSID")
    mp.expect(r"FOLL_SYSID\s+0")
    mp.send("param show MPC_NP")
    assert re.search(r"MPC_NP\s+12(\.0)?\b", mp.expect(r"MPC_NP\s"))
    assert not any("Failed to set" in line or "e-4" in line for line in mp.transcript), \
        mp.transcript


QUIET_S = 60.0


def test_mavproxy_prints_no_repeating_warning_over_a_minute(
        mavproxy: tuple[LinkThread, MavProxy]) -> None:
    """Over 60 s (MAVProxy's own clock: a real minute) no line MAVProxy prints comes back.

    MAVProxy asks for the home position every few seconds until it has one and prints
    every refused command's ack; a vehicle that leaves something unanswered shows here as
    the same line, again and again.
    """
    _, mp = mavproxy
    mp.expect(r"online system 1")
    deadline = time.monotonic() + QUIET_S
    while (left := deadline - time.monotonic()) > 0:
        try:
            mp.transcript.append(mp.lines.get(timeout=left))
        except queue.Empty:
            break
    counts: dict[str, int] = {}
    for line in mp.transcript:
        key = re.sub(r"\d+", "#", line.strip())  # the same message with other numbers
        if key:
            counts[key] = counts.get(key, 0) + 1
    repeated = {k: n for k, n in counts.items() if n >= 3}
    assert not repeated, (repeated, mp.transcript[-40:])
    mp.send("status HOME_POSITION")  # MAVProxy has the home it kept asking for
    mp.expect(r"HOME_POSITION \{.*latitude : 634400000")
