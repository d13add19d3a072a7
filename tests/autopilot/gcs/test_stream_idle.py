"""The stream loop with no ground station: it sleeps, and still takes home at arming."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from pymavlink.dialects.v20 import development as mavlink

from autopilot.gcs.link import GcsLink
from autopilot.params import ParamStore
from autopilot.vtime import run_virtual
from tests.helpers.fake_vehicle import FakeVehicle, scene


@dataclass
class NotifyingVehicle(FakeVehicle):
    """A FakeVehicle that announces its arm and mode changes, as the daemon's core does."""

    listeners: list[Callable[[], None]] = field(default_factory=list)

    def add_state_listener(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` on every arm, disarm and mode change."""
        self.listeners.append(callback)

    def request_arm(self, arm: bool, force: bool) -> tuple[bool, str]:
        """Arm or disarm, then tell the listeners."""
        result = super().request_arm(arm, force)
        for cb in self.listeners:
            cb()
        return result


def _idle_run(vehicle: FakeVehicle) -> tuple[int, tuple[float, float, float] | None, float]:
    """60 s with no ground station, then an arming after the ship has moved: (stream-loop
    passes in the 60 s, home after the arming, virtual seconds from arming to that home)."""
    out: dict[str, object] = {}

    async def main() -> None:
        loop = asyncio.get_running_loop()
        link = GcsLink(vehicle, ParamStore(), [])
        passes = 0
        send_due = link._send_due

        def counting(now: float) -> None:
            nonlocal passes
            passes += 1
            send_due(now)

        link._send_due = counting  # type: ignore[method-assign]
        task = asyncio.create_task(link.run())
        await asyncio.sleep(60.0)
        out["passes"] = passes
        vehicle.base_telemetry = replace(scene(), lat_deg=63.45)  # moved since the first fix
        armed_at = loop.time()
        vehicle.request_arm(True, False)
        while link.home is None or link.home[0] != 63.45:
            await asyncio.sleep(0.001)
        out["home"], out["delay"] = link.home, loop.time() - armed_at
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)

    run_virtual(main())
    return out["passes"], out["home"], out["delay"]  # type: ignore[return-value]


def test_with_no_ground_station_the_stream_loop_sleeps_and_home_is_taken_at_arming() -> None:
    """A vehicle that announces its state changes lets the loop sleep while no ground
    station is there (one pass at start, not 20 a second), and arming still moves home."""
    passes, home, delay = _idle_run(NotifyingVehicle())
    assert passes <= 2, passes
    assert home is not None and home[0] == 63.45
    assert delay < 0.01


def test_a_vehicle_without_state_announcements_is_polled() -> None:
    """Without ``add_state_listener`` the loop looks for changes every 50 ms (the fallback)."""
    passes, home, delay = _idle_run(FakeVehicle())
    assert passes >= 1000, passes
    assert home is not None and home[0] == 63.45
    assert delay <= 0.06


def test_a_ground_station_arriving_after_an_idle_hour_gets_its_heartbeat_at_once() -> None:
    """The first channel wakes the sleeping loop: its HEARTBEAT comes within a second."""
    got: list[tuple[float, bytes]] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        link = GcsLink(NotifyingVehicle(), ParamStore(), [])
        task = asyncio.create_task(link.run())
        await asyncio.sleep(3600.0)
        t0 = loop.time()
        link._make_channel("test", lambda data: got.append((loop.time() - t0, data)), None)
        await asyncio.sleep(1.5)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)

    run_virtual(main())
    codec = mavlink.MAVLink(None)
    beats = [t for t, data in got for m in (codec.parse_buffer(data) or [])
             if m.get_type() == "HEARTBEAT"]
    assert beats and beats[0] <= 1.0, beats
