"""The daemon on real serial ports: pty pairs for every device, real pyserial on real ttys.

The simulator's devices hold the pty masters; the daemon opens the slaves through symlinks
(as udev's /dev/serial/by-id names would be), with UBX from the bow receiver, NMEA from the
stern one, AIS from the target and the STM32 protocol both ways. Then a device is unplugged
(its master closed) and plugged back in (a new pty at the same path).
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.config import parse_config
from autopilot.daemon import Daemon
from autopilot.modes import ModeNumber
from autopilot.sim import _Operator
from autopilot.vtime import VirtualTimeEventLoop
from drivers.transport import ByteStream
from sitl.scenario import load_scenario
from sitl.serve import PtyStream, open_pty
from sitl.world import DEVICE_NAMES, World

UNPLUG_T = 40.0
REPLUG_AFTER_S = 8.0


def _config(link_dir: Path, log_dir: Path) -> str:
    url = {name: f"serial:{link_dir / name}:115200" for name in DEVICE_NAMES}
    return f"""
[vehicle]
vessel = "dtmb5415_2m"
[gnss.bow]
url = "{url['gnss_bow']}"
protocol = "auto"
antenna_x_m = 0.8
[gnss.stern]
url = "{url['gnss_stern']}"
protocol = "auto"
antenna_x_m = -0.8
[actuators]
url = "{url['stm32']}"
[target]
source = "ais"
url = "{url['target']}"
[gcs]
endpoints = ["udpin:127.0.0.1:0"]
[control]
d1_m = 7.0
d2_m = 3.0
[logging]
dir = "{log_dir}"
"""


class Ptys:
    """One pty per device; `unplug` closes a master, the next accept makes a new pty."""

    def __init__(self, link_dir: Path) -> None:
        self.link_dir = link_dir
        self.streams: dict[str, PtyStream] = {n: open_pty(n, link_dir) for n in DEVICE_NAMES}
        self.plugged = {n: asyncio.Event() for n in DEVICE_NAMES}
        for ev in self.plugged.values():
            ev.set()
        self.accepts = dict.fromkeys(DEVICE_NAMES, 0)

    async def accept(self, name: str) -> ByteStream:
        """The World's acceptor: the current pty, or (after an unplug) a new one."""
        await self.plugged[name].wait()
        self.accepts[name] += 1
        if self.streams[name]._closed:
            self.streams[name] = open_pty(name, self.link_dir)
        return self.streams[name]

    async def unplug(self, name: str) -> None:
        """Pull the cable: close the master; plug back in only when `replug` is called."""
        self.plugged[name].clear()
        await self.streams[name].aclose()

    def replug(self, name: str) -> None:
        """Plug it back in (a new pty, the same path)."""
        self.plugged[name].set()

    async def aclose(self) -> None:
        for s in self.streams.values():
            await s.aclose()


async def _run(tmp: Path, unplug: str | None, duration_s: float) -> dict[str, Any]:
    link_dir = tmp / "dev"
    ptys = Ptys(link_dir)
    cfg = parse_config(_config(link_dir, tmp / "logs"), tmp / "config.toml")
    sc = load_scenario("paper-sine")
    sc = replace(sc, target_source=replace(sc.target_source, kind="ais"))
    world = World(sc, accept=ptys.accept, gnss_protocol={"bow": "ubx", "stern": "nmea"},
                  duration_s=duration_s)
    daemon = Daemon(cfg, console_log=False, origin=world.plant.origin)
    operator = _Operator(daemon, world.plant.n_rps)
    seen: dict[str, Any] = {"modes": [], "during": None, "setpoints": 0}

    async def watch() -> None:
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(1.0)
            seen["modes"].append((loop.time(), daemon.core.mode.number))
            link = daemon.links.get("stm32")
            if link is not None:
                seen["setpoints"] = link.tx_bytes

    async def cable() -> None:
        if unplug is None:
            return
        await asyncio.sleep(UNPLUG_T)
        await ptys.unplug(unplug)
        await asyncio.sleep(REPLUG_AFTER_S - 1.0)
        seen["during"] = (daemon.links[unplug].connected, list(daemon.core.monitor.active))
        await asyncio.sleep(1.0)
        ptys.replug(unplug)
        # Back-off (up to 5 s) + first feedback + 1 s of good to clear: poll, up to 20 s.
        seen["after"] = (False, ["not yet"])
        for _ in range(20):
            await asyncio.sleep(1.0)
            seen["after"] = (daemon.links[unplug].connected, list(daemon.core.monitor.active))
            if seen["after"][0] and "Actuator" not in seen["after"][1]:
                break

    try:
        async with asyncio.TaskGroup() as tg:
            d_task = tg.create_task(daemon.run(install_signals=False))
            helpers = [tg.create_task(operator.run()), tg.create_task(watch()),
                       tg.create_task(cable())]
            await world.run(duration_s)
            daemon.request_stop()
            rc = await d_task
            for h in helpers:
                h.cancel()
    finally:
        await ptys.aclose()
    return {"rc": rc, "daemon": daemon, "world": world, "seen": seen, "ptys": ptys}


def _events(daemon: Daemon) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (daemon.log_dir / "events.jsonl").read_text().splitlines()]


def test_daemon_follows_over_real_serial_ports(tmp_path: Path) -> None:
    """NMEA and UBX in, AIS in, STM32 frames out: navigation, target, armed, FOLLOW."""
    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        out = runner.run(_run(tmp_path, None, 40.0))
    d = out["daemon"]
    assert out["rc"] == 0
    assert d.decoders["gnss_bow"].frames_ok > 100 and d.decoders["gnss_stern"].frames_ok > 100
    assert d.core.nav.solution(d.core.now_s).valid
    assert d.core.tracker.valid(d.core.now_s)
    assert (ModeNumber.FOLLOW in {m for _, m in out["seen"]["modes"]})
    assert d.decoders["stm32"].frames_ok > 100  # the board's feedback came back
    assert out["seen"]["setpoints"] > 1000  # setpoint frames went out
    # The board moved the plant's propeller from the daemon's setpoints (the series is 0
    # until armed; BOMPC may brake, so the sign is not asserted).
    assert float(np.max(np.abs(out["world"].series()["n_cmd_rps"]))) > 0.0


def test_unplugged_board_is_picked_up_again(tmp_path: Path) -> None:
    """Board unplugged: the link drops and the actuator failsafe holds; plugged back: resumes."""
    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        out = runner.run(_run(tmp_path, "stm32", 80.0))
    d = out["daemon"]
    connected_during, failsafes_during = out["seen"]["during"]
    assert not connected_during
    assert "Actuator" in failsafes_during
    assert d.links["stm32"].connects >= 2  # reconnected after the replug
    connected_after, failsafes_after = out["seen"]["after"]
    assert connected_after and "Actuator" not in failsafes_after
    texts = [e.get("text") for e in _events(d) if e.get("event") == "announce"]
    assert "Actuator Failsafe" in texts and "Actuator Failsafe Cleared" in texts
    assert out["rc"] == 0


def test_missing_devices_start_report_retry_and_refuse_to_arm(tmp_path: Path) -> None:
    """With no device present the daemon runs, says what is missing, retries, cannot arm."""
    cfg = parse_config(_config(tmp_path / "nothing-here", tmp_path / "logs"),
                       tmp_path / "config.toml")
    daemon = Daemon(cfg, console_log=False)

    async def main() -> tuple[int, tuple[bool, str]]:
        task = asyncio.create_task(daemon.run(install_signals=False))
        await asyncio.sleep(30.0)
        # A failed open of a serial device runs in a thread while virtual time moves on, so
        # on a loaded machine fewer retries fit in the first 30 s: wait for them, bounded in
        # wall time (virtual seconds pass in microseconds, and give the threads no time).
        wall_deadline = time.monotonic() + 60.0
        while (any(link.open_failures < 3 for link in daemon.links.values())
               and time.monotonic() < wall_deadline):
            await asyncio.sleep(1.0)
            time.sleep(0.01)  # real time for the opens running in threads
        refusal = daemon.core.request_arm(True, force=False)
        daemon.request_stop()
        return await task, refusal

    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        rc, (ok, why) = runner.run(main())
    assert rc == 0
    assert not ok and "no GNSS fix" in why and "no actuator link" in why
    for name in ("gnss_bow", "gnss_stern", "stm32", "target"):
        link = daemon.links[name]
        assert link.connects == 0 and link.open_failures >= 3, name  # kept retrying
    start = next(e for e in _events(daemon) if e.get("event") == "daemon_start")
    assert start["devices"] == ["gnss_bow", "gnss_stern", "stm32", "target"]
    status = json.loads((daemon.log_dir / "status.json").read_text())
    assert status["prearm"] and not any(status["links"].values())
