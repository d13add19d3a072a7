"""Simulation time for the devices, taken from the event loop, and the per-connection loop.

`SimClock` reads only ``loop.time()``: under `autopilot.vtime` (``autopilot sim``) timers
fire at once and a run takes no wall time; on a normal loop (``sitl serve``) it runs in real
time, or ``speed`` times faster. Timers are set with ``loop.call_at`` on exact multiples of
a period, so a virtual-time run puts every event at the same instant every time.

`serve_until_closed(stream, produce, on_data)` is the shape every device's ``serve`` has:
write what ``produce`` makes while reading (and handing to ``on_data``) what the peer sends,
until the peer closes the stream or a write fails.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import math
from collections.abc import Awaitable, Callable

from drivers.errors import TransportError
from drivers.transport import ByteStream

DEFAULT_UTC_START = dt.datetime(2024, 6, 1, 12, 0, 0, tzinfo=dt.UTC)
"""UTC at simulation time 0 (fix times, RMC date, UBX iTOW)."""

__all__ = ["DEFAULT_UTC_START", "SimClock", "serve_until_closed"]


class SimClock:
    """Seconds of simulation since ``start()``: (loop.time() − t0) × speed."""

    def __init__(self, speed: float = 1.0) -> None:
        """A clock running ``speed`` simulated seconds per loop second (started lazily)."""
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"SimClock: speed must be > 0, got {speed!r}")
        self.speed = float(speed)
        self._t0: float | None = None

    @property
    def started(self) -> bool:
        """Whether the clock has an epoch yet."""
        return self._t0 is not None

    def start(self) -> None:
        """Make simulation time 0 now (the loop's current time)."""
        self._t0 = asyncio.get_running_loop().time()

    def _epoch(self) -> float:
        """The loop time of sim time 0 (starting the clock if need be)."""
        if self._t0 is None:
            self.start()
        assert self._t0 is not None
        return self._t0

    def now(self) -> float:
        """Simulation time now, s (starts the clock on first use)."""
        t0 = self._epoch()
        return (asyncio.get_running_loop().time() - t0) * self.speed

    def loop_time(self, t_s: float) -> float:
        """The loop time at which simulation time is ``t_s``."""
        return self._epoch() + t_s / self.speed

    async def sleep_until(self, t_s: float) -> None:
        """Wait until simulation time ``t_s`` (returns at once if it has passed)."""
        loop = asyncio.get_running_loop()
        when = self.loop_time(t_s)
        if when <= loop.time():
            await asyncio.sleep(0)
            return
        fut: asyncio.Future[None] = loop.create_future()
        handle = loop.call_at(when, _wake, fut)
        try:
            await fut
        except BaseException:  # cancelled before the timer fired: drop the timer
            handle.cancel()
            raise
        # Woken by the timer: it has run and left the loop's heap, so there is nothing to
        # cancel (a cancel() here would only count it and clear its fields, per sleep).

    def next_tick(self, period_s: float, after_s: float | None = None) -> int:
        """Index k of the first tick k·period_s at or after ``after_s`` (default: now)."""
        t = self.now() if after_s is None else after_s
        return max(0, math.ceil(t / period_s - 1e-9))


def _wake(fut: asyncio.Future[None]) -> None:
    """Timer callback: resolve the sleeper's future unless it was cancelled."""
    if not fut.done():
        fut.set_result(None)


async def _drain(stream: ByteStream, on_data: Callable[[bytes], None] | None) -> None:
    """Read until EOF, handing each chunk to ``on_data``."""
    while True:
        data = await stream.read()
        if not data:
            return
        if on_data is not None:
            on_data(data)


async def serve_until_closed(stream: ByteStream, produce: Callable[[], Awaitable[None]],
                             on_data: Callable[[bytes], None] | None = None) -> None:
    """Run ``produce()`` and a reader on ``stream`` until the peer closes or a write fails."""
    reader = asyncio.ensure_future(_drain(stream, on_data))
    writer = asyncio.ensure_future(produce())
    try:
        done, _ = await asyncio.wait({reader, writer}, return_when=asyncio.FIRST_COMPLETED)
        for task in done:
            exc = task.exception()
            if exc is not None and not isinstance(exc, TransportError | OSError):
                raise exc
    finally:
        for task in (reader, writer):
            task.cancel()
        await asyncio.gather(reader, writer, return_exceptions=True)
