"""Transports: URL parsing, in-memory pipes (also under a virtual clock), a real pty serial
port that is unplugged and re-plugged, and TCP/UDP on 127.0.0.1. No timing assertions:
waits poll a condition with a generous timeout."""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import selectors
import socket
import tty
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

import pytest

from drivers.errors import BadUrlError, TransportError
from drivers.transport import (
    ByteStream,
    Endpoint,
    MemoryHub,
    ReconnectingLink,
    memory_pipe,
    open_stream,
    parse_url,
)

WAIT_S = 10.0


async def eventually(condition: Callable[[], bool], timeout: float = WAIT_S) -> None:
    """Wait until ``condition()`` holds, failing after ``timeout`` seconds."""
    async with asyncio.timeout(timeout):
        while not condition():
            await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def running(link: ReconnectingLink) -> Any:
    """Run ``link.run()`` as a task for the block, then cancel it and check it is gone."""
    task = asyncio.create_task(link.run())
    try:
        yield task
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        assert not link.connected


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def leftover_tasks() -> set[asyncio.Task[Any]]:
    """Tasks still alive besides the current one."""
    return {t for t in asyncio.all_tasks() if t is not asyncio.current_task() and not t.done()}


# ---------------------------------------------------------------------------- URLs


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("serial:/dev/ttyUSB0:115200", Endpoint("", "serial", path="/dev/ttyUSB0", baud=115200)),
        ("serial:/dev/ttyUSB0?baud=9600", Endpoint("", "serial", path="/dev/ttyUSB0", baud=9600)),
        ("serial:///dev/ttyACM1?baud=460800",
         Endpoint("", "serial", path="/dev/ttyACM1", baud=460800)),
        ("serial:/dev/serial/by-id/usb-u-blox_GNSS-if00",
         Endpoint("", "serial", path="/dev/serial/by-id/usb-u-blox_GNSS-if00", baud=115200)),
        ("serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1.2:1.0-port0:38400",
         Endpoint("", "serial", path="/dev/serial/by-path/pci-0000:00:14.0-usb-0:1.2:1.0-port0",
                  baud=38400)),
        ("tcp:127.0.0.1:5760", Endpoint("", "tcp", host="127.0.0.1", port=5760)),
        ("tcp://localhost:5760", Endpoint("", "tcp", host="localhost", port=5760)),
        ("tcpin:0.0.0.0:5760", Endpoint("", "tcpin", host="0.0.0.0", port=5760)),
        ("udpin::14550", Endpoint("", "udpin", host="0.0.0.0", port=14550)),
        ("udp:127.0.0.1:14550", Endpoint("", "udpin", host="127.0.0.1", port=14550)),
        ("udpout:[::1]:14550", Endpoint("", "udpout", host="::1", port=14550)),
        ("memory:bow-gnss", Endpoint("", "memory", path="bow-gnss")),
    ],
)
def test_parse_good_urls(url: str, expected: Endpoint) -> None:
    """Each documented URL form parses into its endpoint."""
    ep = parse_url(url)
    assert (ep.scheme, ep.path, ep.baud, ep.host, ep.port) == (
        expected.scheme, expected.path, expected.baud, expected.host, expected.port)


@pytest.mark.parametrize(
    "url",
    ["", "ttyUSB0", "serial:", "serial:/dev/ttyUSB0?baud=fast", "serial:/dev/x?speed=9600",
     "tcp:5760", "tcp::5760", "tcp:host:99999", "udpout:host:", "ftp:host:21", "memory:"],
)
def test_parse_bad_urls_name_the_url(url: str) -> None:
    """A malformed URL raises one one-line BadUrlError that quotes it."""
    with pytest.raises(BadUrlError) as info:
        parse_url(url)
    message = str(info.value)
    assert repr(url) in message and "\n" not in message


def test_link_rejects_bad_url_at_construction() -> None:
    """A bad URL is a configuration error reported once, not retried forever."""
    with pytest.raises(BadUrlError, match=re.escape("serial:/dev/x?baud=fast")):
        ReconnectingLink("serial:/dev/x?baud=fast", lambda data, t: None)


# ---------------------------------------------------------------------------- memory


async def test_memory_pipe_both_ways_and_eof() -> None:
    """What one end writes the other reads; after aclose the peer drains then sees EOF."""
    a, b = memory_pipe()
    await a.write(b"hello ")
    await a.write(b"world")
    assert await b.read() == b"hello world"
    await b.write(b"back")
    assert await a.read() == b"back"
    await a.write(b"last")
    await a.aclose()
    assert await b.read() == b"last"
    assert await b.read() == b""
    with pytest.raises(TransportError):
        await b.write(b"to nobody")
    with pytest.raises(TransportError):
        await a.write(b"after close")


async def test_memory_hub_connects_by_name() -> None:
    """open_stream('memory:NAME') reaches whoever accepts NAME on the hub."""
    hub = MemoryHub()
    client = await open_stream("memory:stm32", hub=hub)
    device = await hub.accept("stm32")
    await client.write(b"\x01\x00")
    assert await device.read() == b"\x01\x00"
    with pytest.raises(TransportError):
        await open_stream("memory:stm32")  # no hub given
    await client.aclose()
    await device.aclose()


class _VirtualSelector(selectors.DefaultSelector):
    """A selector whose 'wait' jumps a virtual clock to the next timer instead of sleeping."""

    def __init__(self) -> None:
        super().__init__()
        self.now = 0.0

    def select(self, timeout: float | None = None) -> list[Any]:
        if timeout is None:
            raise RuntimeError("virtual loop has nothing scheduled: it would block forever")
        self.now += timeout
        return []


class _VirtualLoop(asyncio.SelectorEventLoop):
    """An event loop on a virtual clock: no OS I/O, so only pure-asyncio code can run on it."""

    def __init__(self) -> None:
        self._virtual = _VirtualSelector()
        super().__init__(self._virtual)

    def time(self) -> float:
        return self._virtual.now


def run_virtual(coro: Coroutine[Any, Any, Any]) -> Any:
    """Run a coroutine to completion on a fresh virtual-clock loop."""
    loop = _VirtualLoop()
    try:
        return loop.run_until_complete(coro)
    finally:
        loop.close()


def test_reconnecting_link_under_virtual_time() -> None:
    """Back-off, reconnection and receive timestamps run on a virtual clock, deterministically."""
    received: list[tuple[bytes, float]] = []
    attempts: list[float] = []

    async def scenario() -> ReconnectingLink:
        loop = asyncio.get_running_loop()
        devices: asyncio.Queue[ByteStream] = asyncio.Queue()

        async def opener() -> ByteStream:
            attempts.append(loop.time())
            if len(attempts) <= 5:
                raise TransportError("device not plugged in")
            ours, theirs = memory_pipe("gnss")
            devices.put_nowait(theirs)
            return ours

        link = ReconnectingLink(opener, lambda d, t: received.append((d, t)),
                                backoff_initial_s=1.0, backoff_max_s=30.0)
        async with running(link):
            device = await devices.get()
            await device.write(b"first")
            await eventually(lambda: len(received) == 1, timeout=3600)
            await asyncio.sleep(100.0)  # a quiet device is fine (no idle timeout set)
            await device.aclose()  # unplugged
            device = await devices.get()
            await device.write(b"second")
            await eventually(lambda: len(received) == 2, timeout=3600)
            assert await link.write(b"to device")
            assert await device.read() == b"to device"
        return link

    link = run_virtual(scenario())
    assert attempts[:6] == [0.0, 1.0, 3.0, 7.0, 15.0, 31.0]  # 1, 2, 4, 8, 16 s back-off
    assert received[0] == (b"first", 31.0)
    assert received[1][0] == b"second" and received[1][1] > 131.0
    assert (link.open_failures, link.connects, link.reconnects) == (5, 2, 1)
    assert link.last_rx_t == received[1][1]


def test_idle_timeout_reopens_a_silent_stream() -> None:
    """With idle_timeout_s set, a stream that goes silent is closed and reopened."""

    async def scenario() -> ReconnectingLink:
        async def opener() -> ByteStream:
            ours, theirs = memory_pipe("quiet")
            opened.append(theirs)
            return ours

        opened: list[ByteStream] = []
        link = ReconnectingLink(opener, lambda d, t: None, idle_timeout_s=2.0,
                                backoff_initial_s=0.5, backoff_max_s=0.5)
        async with running(link):
            await eventually(lambda: link.connects >= 3, timeout=3600)
        return link

    link = run_virtual(scenario())
    assert link.disconnects == 2 and link.last_error == "no data for 2.0 s"


def test_idle_timeout_counts_from_the_last_chunk() -> None:
    """A device sending every 1.5 s stays up under a 2 s idle timeout; once it falls silent
    the link gives up exactly 2 s after its last chunk, and is reopened."""

    async def scenario() -> tuple[ReconnectingLink, list[float], list[float]]:
        loop = asyncio.get_running_loop()
        down_at: list[float] = []
        devices: asyncio.Queue[ByteStream] = asyncio.Queue()

        async def opener() -> ByteStream:
            ours, theirs = memory_pipe("gnss")
            devices.put_nowait(theirs)
            return ours

        def on_state(up: bool) -> None:
            if not up:
                down_at.append(loop.time())

        received: list[float] = []
        link = ReconnectingLink(opener, lambda d, t: received.append(t), idle_timeout_s=2.0,
                                backoff_initial_s=0.5, backoff_max_s=0.5, on_state=on_state)
        async with running(link):
            device = await devices.get()
            for _ in range(20):
                await device.write(b"$GNGGA")
                await asyncio.sleep(1.5)
            await eventually(lambda: link.connects >= 2, timeout=3600)
        return link, received, down_at

    link, received, down_at = run_virtual(scenario())
    assert len(received) == 20 and link.disconnects == 1
    assert down_at[0] == received[-1] + 2.0
    assert link.last_error == "no data for 2.0 s"


def test_idle_watch_leaves_an_outside_cancel_alone() -> None:
    """Cancelling a link that is waiting on a silent stream ends run(), idle timeout or not."""

    async def scenario() -> bool:
        async def opener() -> ByteStream:
            return memory_pipe("quiet")[0]

        link = ReconnectingLink(opener, lambda d, t: None, idle_timeout_s=2.0)
        task = asyncio.ensure_future(link.run())
        await asyncio.sleep(1.0)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await asyncio.sleep(10.0)  # no stray timer wakes anything
        return task.cancelled() and link.disconnects == 0

    assert run_virtual(scenario())


async def test_write_when_down_drops_and_counts() -> None:
    """write() on a link that is not connected returns False at once and counts the drop."""
    async def never() -> ByteStream:
        raise TransportError("absent")

    link = ReconnectingLink(never, lambda d, t: None, backoff_initial_s=0.01, backoff_max_s=0.05)
    async with running(link):
        await eventually(lambda: link.open_failures >= 2)
        assert await link.write(b"lost") is False
        assert link.tx_dropped == 1
    assert "absent" in (link.last_error or "")


async def test_consumer_exception_ends_run() -> None:
    """An exception in on_data is the consumer's bug: it propagates out of run()."""
    a, b = memory_pipe()

    async def opener() -> ByteStream:
        return a

    def broken(data: bytes, t: float) -> None:
        raise ZeroDivisionError("consumer bug")

    link = ReconnectingLink(opener, broken)
    task = asyncio.create_task(link.run())
    await b.write(b"x")
    with pytest.raises(ZeroDivisionError):
        await asyncio.wait_for(task, WAIT_S)
    assert not link.connected


# ---------------------------------------------------------------------------- serial over a pty


def _make_pty(link_path: Path) -> tuple[int, int]:
    """Create a pty pair in raw mode and (re-)point ``link_path`` at its slave, as udev does."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    with contextlib.suppress(FileNotFoundError):
        link_path.unlink()
    link_path.symlink_to(os.ttyname(slave))
    return master, slave


async def _read_master(master: int, want: bytes) -> bytes:
    """Read from a pty master until ``want`` has arrived."""
    got = b""
    async with asyncio.timeout(WAIT_S):
        while want not in got:
            try:
                got += os.read(master, 4096)
            except BlockingIOError:
                await asyncio.sleep(0.01)
    return got


async def test_serial_pty_unplug_and_replug(tmp_path: Path) -> None:
    """Over a real pty: bytes flow both ways; unplugging is noticed; re-plugging reconnects."""
    link_path = tmp_path / "ttyGNSS"
    master, slave = _make_pty(link_path)
    received = bytearray()
    link = ReconnectingLink(f"serial:{link_path}:115200", lambda d, t: received.extend(d),
                            backoff_initial_s=0.05, backoff_max_s=0.2)
    async with running(link):
        await eventually(lambda: link.connected)
        os.write(master, b"$GPHDT,75.5664,T*36\r\n")
        await eventually(lambda: b"*36\r\n" in received)
        assert link.last_rx_t is not None
        assert await link.write(b"\x0a\x01\x07\xe2\x04\x18\xfc\x01\xdf\x98\x00")
        assert (await _read_master(master, b"\xdf\x98\x00")).endswith(b"\xdf\x98\x00")

        # Unplug: the adapter vanishes and udev removes its link.
        os.close(master)
        os.close(slave)
        link_path.unlink()
        await eventually(lambda: not link.connected)
        assert link.disconnects == 1
        await eventually(lambda: link.open_failures >= 2)  # backing off, retrying
        assert await link.write(b"dropped") is False

        # Re-plug: a new pty appears behind the same path.
        master, slave = _make_pty(link_path)
        await eventually(lambda: link.connected)
        assert link.reconnects == 1
        os.write(master, b"after replug")
        await eventually(lambda: b"after replug" in received)
        assert await link.write(b"hello again")
        await _read_master(master, b"hello again")
    os.close(master)
    os.close(slave)
    await eventually(lambda: not leftover_tasks())


async def test_serial_open_failure_names_the_port(tmp_path: Path) -> None:
    """Opening a missing serial device raises a TransportError naming it."""
    missing = tmp_path / "ttyNONE"
    with pytest.raises(TransportError, match="ttyNONE"):
        await open_stream(f"serial:{missing}?baud=9600")


# ---------------------------------------------------------------------------- TCP and UDP


async def test_tcp_server_and_client_links_reconnect() -> None:
    """A tcpin link and a tcp link talk both ways; when the server side drops, both recover."""
    port = free_port()
    at_server = bytearray()
    at_client = bytearray()
    server = ReconnectingLink(f"tcpin:127.0.0.1:{port}", lambda d, t: at_server.extend(d),
                              backoff_initial_s=0.05, backoff_max_s=0.2)
    client = ReconnectingLink(f"tcp:127.0.0.1:{port}", lambda d, t: at_client.extend(d),
                              backoff_initial_s=0.05, backoff_max_s=0.2)
    async with running(server), running(client):
        await eventually(lambda: server.connected and client.connected)
        assert await client.write(b"ping")
        assert await server.write(b"pong")
        await eventually(lambda: at_server == b"ping" and at_client == b"pong")

        await server.disconnect()  # drop the accepted connection, as a crashing peer would
        await eventually(lambda: client.reconnects >= 1 and server.reconnects >= 1)
        await eventually(lambda: server.connected and client.connected)
        assert await client.write(b"again")
        await eventually(lambda: at_server.endswith(b"again"))
    await eventually(lambda: not leftover_tasks())


async def test_tcp_connect_refused_is_retried() -> None:
    """A client whose server is not up yet keeps retrying and connects once it is."""
    port = free_port()
    client = ReconnectingLink(f"tcp:127.0.0.1:{port}", lambda d, t: None,
                              backoff_initial_s=0.05, backoff_max_s=0.1)
    async with running(client):
        await eventually(lambda: client.open_failures >= 2)
        accepted: list[asyncio.StreamWriter] = []
        srv = await asyncio.start_server(lambda r, w: accepted.append(w), "127.0.0.1", port)
        try:
            await eventually(lambda: client.connected)
        finally:
            for w in accepted:
                w.close()
            srv.close()
            await srv.wait_closed()


async def test_udp_in_and_out() -> None:
    """udpout sends to a fixed peer; udpin answers whoever spoke last, and not before."""
    port = free_port(socket.SOCK_DGRAM)
    bound = await open_stream(f"udpin:127.0.0.1:{port}")
    peer = await open_stream(f"udpout:127.0.0.1:{port}")
    try:
        with pytest.raises(TransportError, match="no peer"):
            await bound.write(b"too early")
        await peer.write(b"datagram one")
        await peer.write(b"datagram two")
        async with asyncio.timeout(WAIT_S):
            assert await bound.read() == b"datagram one"
            assert await bound.read() == b"datagram two"
            await bound.write(b"reply")
            assert await peer.read() == b"reply"
    finally:
        await bound.aclose()
        await peer.aclose()
    assert await bound.read() == b""


async def test_udp_link_feeds_datagrams() -> None:
    """A ReconnectingLink over udpin delivers each datagram with its receive time."""
    port = free_port(socket.SOCK_DGRAM)
    got: list[tuple[bytes, float]] = []
    link = ReconnectingLink(f"udpin:127.0.0.1:{port}", lambda d, t: got.append((d, t)))
    async with running(link):
        await eventually(lambda: link.connected)
        sender = await open_stream(f"udpout:127.0.0.1:{port}")
        try:
            for i in range(3):
                await sender.write(b"%d" % i)
            await eventually(lambda: len(got) == 3)
        finally:
            await sender.aclose()
    assert [d for d, _ in got] == [b"0", b"1", b"2"]
    assert all(t > 0 for _, t in got)
