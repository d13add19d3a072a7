"""The virtual-time loop: timers run in order, instantly, and sockets still work."""

from __future__ import annotations

import asyncio
import socket
import time

from autopilot.vtime import run_virtual


def test_sleeps_take_no_wall_time() -> None:
    """An hour of asyncio.sleep passes in well under a second of wall time, in order."""
    order: list[tuple[str, float]] = []

    async def ticker(name: str, period: float, n: int) -> None:
        loop = asyncio.get_running_loop()
        for _ in range(n):
            await asyncio.sleep(period)
            order.append((name, round(loop.time(), 6)))

    async def main() -> float:
        await asyncio.gather(ticker("a", 1.0, 3600), ticker("b", 0.25, 4))
        return asyncio.get_running_loop().time()

    t0 = time.perf_counter()
    end = run_virtual(main())
    assert end == 3600.0
    assert time.perf_counter() - t0 < 5.0
    assert order[:5] == [("b", 0.25), ("b", 0.5), ("b", 0.75), ("a", 1.0), ("b", 1.0)]


def test_timers_due_together_run_in_scheduling_order() -> None:
    """Timers due at one instant run first-scheduled first, whatever was cancelled before.

    asyncio's plain heap would leave that order to the heap's shape: with a few hundred
    cancelled timers pushed in between, it comes out shuffled.
    """
    ran: list[int] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        for i in range(40):
            loop.call_at(5.0, ran.append, i)
            for _ in range(i % 7):  # timers nobody waits on, cancelled at once
                loop.call_at(5.0 + (i % 3), ran.append, -1).cancel()
        await asyncio.sleep(10.0)

    run_virtual(main())
    assert ran == list(range(40))


def test_wait_for_times_out_in_virtual_time() -> None:
    """asyncio.timeout fires at the virtual deadline."""

    async def main() -> float:
        loop = asyncio.get_running_loop()
        try:
            async with asyncio.timeout(30.0):
                await asyncio.Event().wait()
        except TimeoutError:
            return loop.time()
        return -1.0

    assert run_virtual(main()) == 30.0


def test_loopback_udp_still_delivers() -> None:
    """A datagram between two loopback sockets arrives while timers run."""

    async def main() -> bytes:
        loop = asyncio.get_running_loop()
        got: asyncio.Future[bytes] = loop.create_future()

        class Rx(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: object) -> None:
                if not got.done():
                    got.set_result(data)

        rx, _ = await loop.create_datagram_endpoint(Rx, local_addr=("127.0.0.1", 0))
        port = rx.get_extra_info("sockname")[1]
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.sendto(b"hello", ("127.0.0.1", port))
        data = await asyncio.wait_for(got, 10.0)
        tx.close()
        rx.close()
        return data

    assert run_virtual(main()) == b"hello"



def test_time_lands_on_a_timer_exactly() -> None:
    """A timer sees loop.time() equal to its own due time: time jumps to it, rather than
    adding the gap to now (0.7171875907877876 + (186.2425869997039 − 0.7171875907877876)
    is one unit in the last place short of 186.2425869997039)."""
    now, due = 0.7171875907877876, 186.2425869997039
    assert now + (due - now) != due
    seen: list[float] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        await asyncio.sleep(now)
        loop.call_at(due, lambda: seen.append(loop.time()))
        await asyncio.sleep(200.0)

    run_virtual(main())
    assert seen == [due]
