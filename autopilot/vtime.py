"""A virtual-time asyncio event loop: timers fire as fast as the machine allows.

The loop's clock (``loop.time()``) starts at 0 and jumps forward to the next timer whenever
nothing is ready, so a 10-minute scenario runs in seconds and the same inputs give the same
run. Real file descriptors (loopback sockets for a ground station) are still polled, without
blocking, whenever the loop has nothing ready at the present instant (before time moves on).

Timers due at the same instant run in the order they were scheduled (`_OrderedTimerHandle`).
asyncio's own heap leaves that order to the heap's shape, which depends on every timer ever
pushed, cancelled ones included, so a change to a timer nobody waits on would move a run.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import selectors
from collections.abc import Mapping
from typing import Any


class _VirtualSelector(selectors.BaseSelector):
    """Wraps a real selector: polls it without blocking, and advances virtual time instead."""

    def __init__(self, clock: VirtualClock) -> None:
        self._real = selectors.DefaultSelector()
        self._clock = clock
        self._loop: Any = None

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        """The loop whose timer heap says where time jumps to (its first timer's due time)."""
        self._loop = loop

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout == 0:
            # Callbacks are ready at this instant: run them first. Outside I/O has no
            # virtual time of its own; it is looked for before time moves on (below).
            return []
        events = self._real.select(0)
        if events:
            return events
        if timeout is None:
            # Nothing is scheduled: only outside I/O can wake us. Wait for it in real time.
            return self._real.select(0.05)
        if timeout > 0:
            # asyncio asks for a wait of (first timer's due time − now). Jump to that due
            # time itself, not now + the difference: a sum of differences rounds, and how it
            # rounds would depend on every timer the loop stopped at on the way.
            heap = self._loop._scheduled if self._loop is not None else None  # rebuilt at times
            when = heap[0].when() if heap else None
            if when is not None and when - self._clock.now_s <= timeout:
                self._clock.jump_to(when)
            else:
                self._clock.advance(timeout)
        return []

    def close(self) -> None:
        self._real.close()

    def get_map(self) -> Mapping[Any, selectors.SelectorKey]:
        return self._real.get_map()


class VirtualClock:
    """Seconds of virtual time since the loop started."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.now_s = start_s

    def advance(self, dt_s: float) -> None:
        """Move time forward by dt_s (never backward)."""
        if dt_s > 0:
            self.now_s += dt_s

    def jump_to(self, t_s: float) -> None:
        """Move time forward to t_s exactly (never backward)."""
        if t_s > self.now_s:
            self.now_s = t_s


class _OrderedTimerHandle(asyncio.TimerHandle):
    """A timer that sorts by (due time, scheduling order): ties run first-scheduled first."""

    __slots__ = ("_key",)

    def __init__(self, when: float, seq: int, callback: Any, args: Any,
                 loop: asyncio.AbstractEventLoop, context: Any = None) -> None:
        asyncio.TimerHandle.__init__(self, when, callback, args, loop, context)
        self._key = (when, seq)

    def __lt__(self, other: Any) -> bool:
        return self._key < other._key  # type: ignore[no-any-return]


class VirtualTimeEventLoop(asyncio.SelectorEventLoop):
    """A selector event loop whose time() is virtual, with timers in a deterministic order."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.clock = VirtualClock(start_s)
        self._next_seq = itertools.count().__next__
        selector = _VirtualSelector(self.clock)
        super().__init__(selector=selector)
        selector.attach(self)

    def time(self) -> float:
        """The loop's clock: virtual seconds."""
        return self.clock.now_s

    def call_at(self, when: float, callback: Any, *args: Any,  # type: ignore[override]
                context: Any = None) -> asyncio.TimerHandle:
        """asyncio's call_at, with a timer that breaks ties by scheduling order."""
        if when is None:
            raise TypeError("when cannot be None")
        if self._closed:  # type: ignore[attr-defined]
            raise RuntimeError("Event loop is closed")
        if self._debug:  # type: ignore[attr-defined]
            self._check_thread()  # type: ignore[attr-defined]
        timer = _OrderedTimerHandle(when, self._next_seq(), callback, args, self, context)
        if timer._source_traceback:
            del timer._source_traceback[-1]
        heapq.heappush(self._scheduled, timer)  # type: ignore[attr-defined]
        timer._scheduled = True  # type: ignore[attr-defined]
        return timer


def run_virtual(coro: Any, start_s: float = 0.0) -> Any:
    """Run a coroutine to completion on a fresh virtual-time loop."""
    with asyncio.Runner(loop_factory=lambda: VirtualTimeEventLoop(start_s)) as runner:
        return runner.run(coro)


class _ScaledSelector(_VirtualSelector):
    """A real selector whose timeouts are in scaled (sim) seconds."""

    def __init__(self, speed: float) -> None:
        self._real = selectors.DefaultSelector()
        self._speed = speed

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        return self._real.select(None if timeout is None else max(0.0, timeout) / self._speed)


class ScaledTimeEventLoop(asyncio.SelectorEventLoop):
    """Real time sped up (or slowed) by ``speed``: loop.time() runs ``speed`` × the wall."""

    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0.0:
            raise ValueError(f"speed must be > 0, got {speed}")
        import time

        self._speed = speed
        self._mono = time.monotonic
        self._t0 = self._mono()
        super().__init__(selector=_ScaledSelector(speed))

    def time(self) -> float:
        """Scaled seconds since the loop was made."""
        return (self._mono() - self._t0) * self._speed
