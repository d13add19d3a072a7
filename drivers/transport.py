"""Async byte streams (serial, TCP, UDP, in-memory) and a link that reconnects by itself.

Every transport is a `ByteStream`: ``await read()`` returns the next bytes (b"" once the
peer has closed), ``await write(data)`` sends, ``await aclose()`` releases everything.
`open_stream(url)` opens one from a URL:

=====================================  ==================================================
``serial:/dev/ttyUSB0:115200``         serial port (pyserial-asyncio-fast); also
``serial:/dev/ttyUSB0?baud=115200``    ``serial:///dev/...``; baud defaults to 115200
``tcp:HOST:PORT``                      TCP client (``tcp://HOST:PORT`` too)
``tcpin:HOST:PORT``                    TCP server: waits for one client, serves it
``udpout:HOST:PORT``                   UDP to a fixed peer (and its replies)
``udpin:HOST:PORT`` / ``udp:...``      UDP bound locally; replies go to the last sender
``memory:NAME``                        in-process pipe end from a `MemoryHub`
=====================================  ==================================================

`memory_pipe()` makes a connected pair of in-memory streams from plain asyncio primitives
(no file descriptors, no threads), so a virtual-time event loop can run them.

`ReconnectingLink` is the long-lived coroutine the daemon runs per device: open, read and
hand each chunk to a callback with its receive time (``loop.time()``), and on error or EOF
close, back off exponentially, and reopen — so a USB adapter unplugged and plugged back in
(udev re-creating the same ``/dev/serial/by-id/...`` link) is picked up again. Back-off has
no random jitter, so runs under a virtual clock stay deterministic.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import logging
import re
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from urllib.parse import parse_qs

from drivers.errors import BadUrlError, TransportError

log = logging.getLogger(__name__)

READ_SIZE = 4096
DEFAULT_BAUD = 115200
CLOSE_TIMEOUT_S = 2.0
CONNECT_TIMEOUT_S = 5.0
UDP_QUEUE_MAX = 256


class ByteStream(abc.ABC):
    """A bidirectional byte stream with explicit lifetime."""

    name: str = "stream"
    write_waits: bool = True
    """Whether ``write`` may wait (for a serial or TCP buffer to drain); a `ReconnectingLink`
    bounds such writes by its ``write_timeout_s``. False where a write hands the bytes over
    at once or fails (UDP datagrams, in-memory pipes)."""

    @abc.abstractmethod
    async def read(self) -> bytes:
        """Return the next received bytes (at least one), or b"" once the peer has closed."""

    @abc.abstractmethod
    async def write(self, data: bytes) -> None:
        """Send ``data``; raise `TransportError` if the stream cannot."""

    @abc.abstractmethod
    async def aclose(self) -> None:
        """Close the stream and release its resources (idempotent)."""

    async def __aenter__(self) -> ByteStream:
        """Enter ``async with``: the stream itself."""
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        """Leave ``async with``: close."""
        await self.aclose()


# ---------------------------------------------------------------------------- URLs


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed transport URL."""

    url: str
    scheme: str
    """``serial``, ``tcp``, ``tcpin``, ``udpin``, ``udpout`` or ``memory``."""
    path: str = ""
    """Device path (serial) or endpoint name (memory)."""
    baud: int = 0
    host: str = ""
    port: int = 0


_SCHEME = re.compile(r"^([a-z]+):(.*)$")
_HOST_PORT = re.compile(r"^(?:\[(?P<v6>[^\]]+)\]|(?P<host>[^:\[\]]*)):(?P<port>\d+)$")


def _bad(url: str, rule: str) -> BadUrlError:
    """Build the one-line error for a malformed URL."""
    return BadUrlError(f"bad transport URL {url!r}: {rule}")


def _host_port(url: str, rest: str, *, bind: bool) -> tuple[str, int]:
    """Parse ``HOST:PORT`` (``[v6]:PORT`` too); an empty host binds all when ``bind``."""
    match = _HOST_PORT.match(rest.removeprefix("//"))
    if match is None:
        raise _bad(url, "expected HOST:PORT")
    host = match["v6"] or match["host"] or ""
    port = int(match["port"])
    if not host:
        if not bind:
            raise _bad(url, "a host is required")
        host = "0.0.0.0"
    if not (0 if bind else 1) <= port <= 65535:
        raise _bad(url, f"port {port} outside {0 if bind else 1}..65535")
    return host, port


def parse_url(url: str) -> Endpoint:
    """Parse a transport URL, raising `BadUrlError` (one line, naming the URL) if malformed."""
    match = _SCHEME.match(url.strip()) if isinstance(url, str) else None
    if match is None:
        raise _bad(str(url), "expected SCHEME:ADDRESS (serial, tcp, tcpin, udpin, udpout, memory)")
    scheme, rest = match[1], match[2]
    if scheme == "serial":
        rest = rest.removeprefix("//")
        path, _, query = rest.partition("?")
        if query:
            params = parse_qs(query, strict_parsing=False)
            if set(params) - {"baud"} or len(params.get("baud", [])) != 1:
                raise _bad(url, "the only serial option is ?baud=N")
            baud_text = params["baud"][0]
        else:
            head, sep, tail = path.rpartition(":")
            baud_text = tail if sep and tail.isdigit() else str(DEFAULT_BAUD)
            path = head if sep and tail.isdigit() else path
        if not baud_text.isdigit() or not 50 <= int(baud_text) <= 12_000_000:
            raise _bad(url, f"baud {baud_text!r} is not a rate in 50..12000000")
        if not path:
            raise _bad(url, "a device path is required")
        return Endpoint(url, "serial", path=path, baud=int(baud_text))
    if scheme in ("tcp", "udpout"):
        host, port = _host_port(url, rest, bind=False)
        return Endpoint(url, scheme, host=host, port=port)
    if scheme in ("tcpin", "udpin", "udp"):
        host, port = _host_port(url, rest, bind=True)
        return Endpoint(url, "udpin" if scheme == "udp" else scheme, host=host, port=port)
    if scheme == "memory":
        if not rest:
            raise _bad(url, "a memory endpoint name is required")
        return Endpoint(url, "memory", path=rest)
    raise _bad(url, f"unknown scheme {scheme!r} (serial, tcp, tcpin, udpin, udpout, memory)")


# ---------------------------------------------------------------------------- asyncio streams


class AsyncioByteStream(ByteStream):
    """A `ByteStream` over an asyncio (reader, writer) pair: serial ports and TCP."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, name: str):
        """Wrap an open reader/writer pair; ``name`` appears in errors."""
        self.name = name
        self._reader = reader
        self._writer = writer
        self._closed = False

    async def read(self) -> bytes:
        """Return the next bytes, b"" at EOF; raise `TransportError` on a failed read."""
        if self._closed:
            return b""
        try:
            return await self._reader.read(READ_SIZE)
        except OSError as exc:  # includes serial.SerialException
            raise TransportError(f"{self.name}: read failed: {exc}") from exc

    async def write(self, data: bytes) -> None:
        """Send ``data`` and wait for the transport to take it."""
        if self._closed or self._writer.is_closing():
            raise TransportError(f"{self.name}: write on a closed stream")
        try:
            self._writer.write(data)
            await self._writer.drain()
        except OSError as exc:
            raise TransportError(f"{self.name}: write failed: {exc}") from exc

    def write_nowait(self, data: bytes) -> None:
        """Queue ``data`` without waiting (for callers that must not block; see `buffered_bytes`).

        Raises `TransportError` on a closed stream, as `write` does.
        """
        if self._closed or self._writer.is_closing():
            raise TransportError(f"{self.name}: write on a closed stream")
        self._writer.write(data)

    @property
    def buffered_bytes(self) -> int:
        """Bytes queued in the transport and not yet sent."""
        return self._writer.transport.get_write_buffer_size()

    async def aclose(self) -> None:
        """Close the transport and wait (bounded) until it has released the device/socket."""
        if self._closed:
            return
        self._closed = True
        self._writer.close()
        with contextlib.suppress(OSError, TimeoutError):
            async with asyncio.timeout(CLOSE_TIMEOUT_S):
                await self._writer.wait_closed()


async def open_serial(path: str, baud: int, name: str | None = None) -> AsyncioByteStream:
    """Open a serial port exclusively (8N1, no flow control) with pyserial-asyncio-fast."""
    import serial_asyncio_fast  # only a serial link needs pyserial (not a memory pipe)

    label = name or f"serial:{path}:{baud}"
    try:
        reader, writer = await serial_asyncio_fast.open_serial_connection(
            url=path, baudrate=baud, exclusive=True
        )
    except (OSError, ValueError) as exc:
        raise TransportError(f"{label}: cannot open: {exc}") from exc
    return AsyncioByteStream(reader, writer, label)


async def open_tcp(host: str, port: int, name: str | None = None) -> AsyncioByteStream:
    """Connect to a TCP server (bounded by `CONNECT_TIMEOUT_S`)."""
    label = name or f"tcp:{host}:{port}"
    try:
        async with asyncio.timeout(CONNECT_TIMEOUT_S):
            reader, writer = await asyncio.open_connection(host, port)
    except (OSError, TimeoutError) as exc:
        raise TransportError(f"{label}: cannot connect: {exc!r}") from exc
    return AsyncioByteStream(reader, writer, label)


async def accept_tcp(host: str, port: int, name: str | None = None) -> AsyncioByteStream:
    """Listen on ``host:port`` until one client connects; stop listening and serve it."""
    label = name or f"tcpin:{host}:{port}"
    loop = asyncio.get_running_loop()
    accepted: asyncio.Future[tuple[asyncio.StreamReader, asyncio.StreamWriter]]
    accepted = loop.create_future()

    def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if accepted.done():
            writer.close()  # one client at a time; a second is refused
        else:
            accepted.set_result((reader, writer))

    try:
        server = await asyncio.start_server(on_client, host, port)
    except OSError as exc:
        raise TransportError(f"{label}: cannot listen: {exc}") from exc
    try:
        reader, writer = await accepted
    finally:
        server.close()
    return AsyncioByteStream(reader, writer, label)


# ---------------------------------------------------------------------------- UDP


class _UdpProtocol(asyncio.DatagramProtocol):
    """Queues received datagrams and remembers who sent the last one."""

    def __init__(self) -> None:
        self.queue: deque[bytes] = deque()
        self.arrived = asyncio.Event()
        self.peer: tuple[str, int] | None = None
        self.closed = False
        self.dropped = 0

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if len(self.queue) >= UDP_QUEUE_MAX:
            self.queue.popleft()
            self.dropped += 1
        self.queue.append(data)
        self.peer = addr
        self.arrived.set()

    def error_received(self, exc: Exception) -> None:
        pass  # ICMP "port unreachable" for udpout: UDP has no connection to lose

    def connection_lost(self, exc: Exception | None) -> None:
        self.closed = True
        self.arrived.set()


class UdpByteStream(ByteStream):
    """A `ByteStream` over a UDP socket; each read returns one datagram."""

    write_waits = False  # sendto queues the datagram or raises

    def __init__(
        self,
        transport: asyncio.DatagramTransport,
        protocol: _UdpProtocol,
        name: str,
        *,
        connected: bool,
    ) -> None:
        """Wrap an open datagram endpoint (``connected``: it has a fixed peer)."""
        self.name = name
        self._transport = transport
        self._protocol = protocol
        self._connected = connected

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (host, port), e.g. to learn an ephemeral port."""
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def datagrams_dropped(self) -> int:
        """Datagrams discarded because the receive queue was full."""
        return self._protocol.dropped

    async def read(self) -> bytes:
        """Return the next datagram (b"" once closed)."""
        proto = self._protocol
        while not proto.queue:
            if proto.closed:
                return b""
            proto.arrived.clear()
            await proto.arrived.wait()
        return proto.queue.popleft()

    async def write(self, data: bytes) -> None:
        """Send one datagram, to the fixed peer or to the last sender."""
        if self._transport.is_closing():
            raise TransportError(f"{self.name}: write on a closed socket")
        if self._connected:
            self._transport.sendto(data)
        elif self._protocol.peer is None:
            raise TransportError(f"{self.name}: no peer has sent anything yet")
        else:
            self._transport.sendto(data, self._protocol.peer)

    async def aclose(self) -> None:
        """Close the socket."""
        self._transport.close()


async def open_udp(
    host: str, port: int, *, bind: bool, name: str | None = None
) -> UdpByteStream:
    """Open UDP: bound to ``host:port`` (``bind``) or sending to the peer ``host:port``."""
    label = name or f"{'udpin' if bind else 'udpout'}:{host}:{port}"
    loop = asyncio.get_running_loop()
    try:
        if bind:
            transport, protocol = await loop.create_datagram_endpoint(
                _UdpProtocol, local_addr=(host, port)
            )
        else:
            transport, protocol = await loop.create_datagram_endpoint(
                _UdpProtocol, remote_addr=(host, port)
            )
    except OSError as exc:
        raise TransportError(f"{label}: cannot open: {exc}") from exc
    return UdpByteStream(transport, protocol, label, connected=not bind)


# ---------------------------------------------------------------------------- memory


class _Channel:
    """One direction of an in-memory pipe.

    A reader waits on a future of its own in ``waiters``, which `wake` resolves: what an
    `asyncio.Event` would do, without a coroutine of its own in every wait (a pipe carries
    every message of a simulated device).
    """

    def __init__(self) -> None:
        self.buf = bytearray()
        self.eof = False
        self.waiters: list[asyncio.Future[None]] = []

    def wake(self) -> None:
        """Wake every reader waiting for data or EOF."""
        for fut in self.waiters:
            if not fut.done():
                fut.set_result(None)


class MemoryByteStream(ByteStream):
    """One end of an in-memory pipe (see `memory_pipe`)."""

    write_waits = False  # appends to the peer's buffer

    def __init__(self, name: str, rx: _Channel, tx: _Channel) -> None:
        """Read from ``rx``, write to ``tx``."""
        self.name = name
        self._rx = rx
        self._tx = tx
        self._closed = False

    async def read(self) -> bytes:
        """Return everything buffered (up to `READ_SIZE`), waiting if empty; b"" at EOF."""
        while True:
            buf = self._rx.buf
            if buf and not self._closed:
                if len(buf) <= READ_SIZE:  # the usual case: take it all, one copy
                    data = bytes(buf)
                    buf.clear()
                    return data
                data = bytes(buf[:READ_SIZE])
                del buf[:READ_SIZE]
                return data
            if self._rx.eof or self._closed:
                return b""
            fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
            waiters = self._rx.waiters
            waiters.append(fut)
            try:
                await fut
            finally:
                waiters.remove(fut)

    async def write(self, data: bytes) -> None:
        """Append ``data`` to the peer's receive buffer (never blocks)."""
        if self._closed:
            raise TransportError(f"{self.name}: write on a closed stream")
        if self._tx.eof:
            raise TransportError(f"{self.name}: peer has closed")
        self._tx.buf += data
        self._tx.wake()

    async def aclose(self) -> None:
        """Close this end: the peer reads what is buffered, then EOF; its writes fail."""
        if self._closed:
            return
        self._closed = True
        for channel in (self._rx, self._tx):
            channel.eof = True
            channel.wake()


def memory_pipe(name: str = "memory") -> tuple[MemoryByteStream, MemoryByteStream]:
    """Return two connected in-memory streams: what one writes, the other reads."""
    a_to_b, b_to_a = _Channel(), _Channel()
    return (
        MemoryByteStream(f"{name}[a]", rx=b_to_a, tx=a_to_b),
        MemoryByteStream(f"{name}[b]", rx=a_to_b, tx=b_to_a),
    )


class MemoryHub:
    """Named in-memory endpoints, so ``memory:NAME`` URLs work inside one process.

    The device side (e.g. the simulator) calls ``await hub.accept(NAME)``; the daemon side
    opens ``memory:NAME`` (via `open_stream(url, hub=hub)`), which makes a fresh pipe and
    hands the other end to the acceptor. A connection not yet accepted is replaced by a
    newer one (as a re-plugged device replaces the old).
    """

    def __init__(self) -> None:
        """Start with no pending connections."""
        self._pending: dict[str, MemoryByteStream] = {}
        self._arrived: dict[str, asyncio.Event] = {}

    def _event(self, name: str) -> asyncio.Event:
        """The event set when a connection for ``name`` is pending."""
        return self._arrived.setdefault(name, asyncio.Event())

    async def connect(self, name: str) -> MemoryByteStream:
        """Open a connection to the endpoint ``name`` and return the caller's end."""
        ours, theirs = memory_pipe(f"memory:{name}")
        stale = self._pending.pop(name, None)
        if stale is not None:
            await stale.aclose()
        self._pending[name] = theirs
        self._event(name).set()
        return ours

    async def accept(self, name: str) -> MemoryByteStream:
        """Wait for the next connection to ``name`` and return the acceptor's end."""
        event = self._event(name)
        while name not in self._pending:
            event.clear()
            await event.wait()
        return self._pending.pop(name)


async def open_stream(url: str, *, hub: MemoryHub | None = None) -> ByteStream:
    """Open the byte stream a URL names (see the module docstring for the forms)."""
    ep = parse_url(url)
    if ep.scheme == "serial":
        return await open_serial(ep.path, ep.baud, url)
    if ep.scheme == "tcp":
        return await open_tcp(ep.host, ep.port, url)
    if ep.scheme == "tcpin":
        return await accept_tcp(ep.host, ep.port, url)
    if ep.scheme in ("udpin", "udpout"):
        return await open_udp(ep.host, ep.port, bind=ep.scheme == "udpin", name=url)
    if hub is None:
        raise TransportError(f"{url}: memory endpoints need a MemoryHub")
    return await hub.connect(ep.path)


# ---------------------------------------------------------------------------- reconnecting link

Opener = Callable[[], Awaitable[ByteStream]]
DataCallback = Callable[[bytes, float], None]


class _IdleWatch:
    """Cancels the reading task once one read has waited ``idle_s``, as ``asyncio.timeout``
    around each read would, with one timer per idle period instead of one per chunk.

    The timer is set for the first read's deadline; when it fires while a later read is
    under way it moves to that read's deadline, and it cancels the task only when the read
    in progress has waited the whole ``idle_s``. Like ``asyncio.timeout``, it tells its own
    cancellation from anyone else's by the task's cancel count (``timed_out``).
    """

    def __init__(self, idle_s: float) -> None:
        self.idle_s = idle_s
        self._loop = asyncio.get_running_loop()
        self._task = asyncio.current_task()
        self._cancelling = 0
        self._read_t: float | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._armed_at = 0.0
        self._fired = False

    def start_read(self) -> None:
        """A read begins now: it times out at now + idle_s."""
        self._read_t = self._loop.time()
        if self._handle is None:
            assert self._task is not None
            self._cancelling = self._task.cancelling()
            self._arm(self._read_t + self.idle_s)

    def end_read(self) -> None:
        """The read ended (data, EOF, error or cancellation)."""
        self._read_t = None

    def stop(self) -> None:
        """Drop the timer (the connection is over)."""
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    def timed_out(self) -> bool:
        """Whether the CancelledError being handled is this watch's, and take it back."""
        if not self._fired:
            return False
        self._fired = False
        assert self._task is not None
        return self._task.uncancel() <= self._cancelling

    def _arm(self, when: float) -> None:
        self._armed_at = when
        self._handle = self._loop.call_at(when, self._check)

    def _check(self) -> None:
        self._handle = None
        if self._read_t is None:
            return  # between connections: the next read sets the timer again
        due = self._read_t + self.idle_s
        if due <= self._armed_at:
            self._fired = True
            assert self._task is not None
            self._task.cancel()
        else:
            self._arm(due)


class ReconnectingLink:
    """Keeps a byte stream open for the daemon's lifetime, reopening it after every failure.

    ``await link.run()`` is the long-lived task: it opens the stream, calls
    ``on_data(chunk, t)`` for every chunk read (``t`` = ``loop.time()`` at receipt), and on a
    read error, EOF, or ``idle_timeout_s`` of silence closes it, waits (back-off starting at
    ``backoff_initial_s``, doubling to ``backoff_max_s``) and reopens. The back-off resets
    once a connection has delivered data. Cancelling ``run()`` closes the stream and returns
    nothing left behind. An exception raised by ``on_data`` is the consumer's bug: it ends
    ``run()`` (and so is seen by the task group), it is not treated as a link failure.
    """

    def __init__(
        self,
        target: str | Opener,
        on_data: DataCallback,
        *,
        name: str | None = None,
        backoff_initial_s: float = 0.5,
        backoff_max_s: float = 5.0,
        idle_timeout_s: float | None = None,
        write_timeout_s: float = 1.0,
        hub: MemoryHub | None = None,
        on_state: Callable[[bool], None] | None = None,
    ) -> None:
        """Link to ``target`` (a URL, checked now, or an async opener) feeding ``on_data``."""
        if isinstance(target, str):
            parse_url(target)  # a bad URL is a configuration error: fail now, once
            url = target
            self._opener: Opener = lambda: open_stream(url, hub=hub)
            self.name = name or url
        else:
            self._opener = target
            self.name = name or str(getattr(target, "__name__", "link"))
        if not 0 < backoff_initial_s <= backoff_max_s:
            raise ValueError("need 0 < backoff_initial_s <= backoff_max_s")
        self._on_data = on_data
        self._on_state = on_state
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.idle_timeout_s = idle_timeout_s
        self.write_timeout_s = write_timeout_s
        self._stream: ByteStream | None = None
        self._connected_event = asyncio.Event()
        self.last_rx_t: float | None = None
        """Loop time of the last received chunk (None before any)."""
        self.connects = 0
        """Successful opens, the first included."""
        self.open_failures = 0
        self.disconnects = 0
        self.rx_bytes = 0
        self.tx_bytes = 0
        self.tx_dropped = 0
        """Writes dropped because the link was down, or failed/timed out."""
        self.last_error: str | None = None
        """Why the last open or connection failed (kept after a reconnect, for status)."""

    @property
    def connected(self) -> bool:
        """Whether a stream is open right now."""
        return self._stream is not None

    @property
    def reconnects(self) -> int:
        """Successful opens after the first."""
        return max(self.connects - 1, 0)

    async def wait_connected(self) -> None:
        """Wait until the link is connected (wrap in ``asyncio.timeout`` to bound it)."""
        while self._stream is None:
            self._connected_event.clear()
            await self._connected_event.wait()

    async def write(self, data: bytes) -> bool:
        """Send ``data`` if connected; otherwise (or on failure/timeout) drop it and count."""
        stream = self._stream
        if stream is None:
            self.tx_dropped += 1
            return False
        try:
            if stream.write_waits:
                async with asyncio.timeout(self.write_timeout_s):
                    await stream.write(data)
            else:
                await stream.write(data)
        except (TransportError, OSError, TimeoutError) as exc:
            self.tx_dropped += 1
            self._note_error(f"write failed: {exc}")
            return False
        self.tx_bytes += len(data)
        return True

    async def disconnect(self) -> None:
        """Close the current stream (if any); ``run()`` reopens it after the back-off."""
        stream = self._stream
        if stream is not None:
            await stream.aclose()

    async def run(self) -> None:
        """Open, read, and reopen forever (until cancelled)."""
        loop = asyncio.get_running_loop()
        delay = self.backoff_initial_s
        while True:
            try:
                stream = await self._opener()
            except (TransportError, OSError, TimeoutError) as exc:
                self.open_failures += 1
                self._note_error(f"open failed: {self._strip(str(exc))}")
                await asyncio.sleep(delay)
                delay = min(delay * 2.0, self.backoff_max_s)
                continue
            self._set_stream(stream)
            got_data = False
            reason: str | None = None  # stays None when cancelled
            idle = None if self.idle_timeout_s is None else _IdleWatch(self.idle_timeout_s)
            try:
                while True:
                    data = await self._read(stream, idle)
                    if isinstance(data, str):
                        reason = data
                        break
                    got_data = True
                    t = loop.time()
                    self.last_rx_t = t
                    self.rx_bytes += len(data)
                    self._on_data(data, t)
            finally:
                if idle is not None:
                    idle.stop()
                self._set_stream(None, reason)
                await stream.aclose()
            if got_data:
                delay = self.backoff_initial_s
            await asyncio.sleep(delay)
            delay = min(delay * 2.0, self.backoff_max_s)

    async def _read(self, stream: ByteStream, idle: _IdleWatch | None) -> bytes | str:
        """Read one chunk; on EOF, failure or idle timeout return the reason instead."""
        try:
            if idle is None:
                data = await stream.read()
            else:
                idle.start_read()
                try:
                    data = await stream.read()
                finally:
                    idle.end_read()
        except asyncio.CancelledError:
            if idle is not None and idle.timed_out():
                return f"no data for {self.idle_timeout_s} s"
            raise
        except (TransportError, OSError) as exc:
            return str(exc)
        return data if data else "closed by peer (EOF)"

    def _set_stream(self, stream: ByteStream | None, reason: str | None = None) -> None:
        """Record the open stream (or its loss, and why; None = stopped) and announce it."""
        self._stream = stream
        if stream is not None:
            self.connects += 1
            self._connected_event.set()
            log.info("link %s: connected (%d reconnects)", self.name, self.reconnects)
        elif reason is None:
            log.info("link %s: stopped", self.name)
        else:
            self.disconnects += 1
            self.last_error = reason
            log.warning("link %s: down: %s", self.name, self._strip(reason))
        if self._on_state is not None:
            self._on_state(stream is not None)

    def _strip(self, text: str) -> str:
        """Drop a leading copy of the link's own name from an error text."""
        return text.removeprefix(f"{self.name}: ")

    def _note_error(self, text: str) -> None:
        """Remember the latest error; log it only when it changes (no log flood on retry)."""
        if text != self.last_error:
            log.warning("link %s: %s", self.name, self._strip(text))
        self.last_error = text
