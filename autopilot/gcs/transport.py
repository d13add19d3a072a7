"""Ground-station transports: endpoint strings, per-peer channels, UDP/TCP/serial endpoints.

An *endpoint* is one configured link (`udpin:0.0.0.0:14550`, `udpout:host:port`,
`tcpin:0.0.0.0:5760`, `tcp:host:port`, `serial:/dev/ttyUSB0:57600`); a *channel* is one
conversation with one peer on it, with its own MAVLink codec (sequence numbers, parser
buffer), its own stream rates and its own send path. A `udpin` endpoint learns a channel per
sending address; `tcpin` makes one per connection; the others have one.

Every channel shares the vehicle's `Signing` state (one replay table for all links) and the
telemetry log. A message sent to several channels is logged once, as the first channel that
sends it packs it (`send(msg, log=False)` on the others). Sending never blocks: a stream
transport whose buffer is full drops telemetry rather than queueing it (`Channel.congested`).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, TypeAlias

import structlog

from autopilot.gcs.signing import Signing, SigningMAVLink
from autopilot.gcs.tlog import TlogWriter
from drivers.errors import BadUrlError
from drivers.transport import (
    AsyncioByteStream,
    ByteStream,
    ReconnectingLink,
    open_stream,
    parse_url,
)

log = structlog.get_logger(__name__)

EndpointKind = Literal["udpin", "udpout", "tcpin", "tcp", "serial"]
Message: TypeAlias = Any
"""A pymavlink message object. pymavlink ships no type information and each message class
has its own fields, so the link types them as Any."""
MessageHandler = Callable[["Channel", Message], None]

_ALIASES: dict[str, EndpointKind] = {
    "udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcpin": "tcpin", "tcp": "tcp",
    "serial": "serial",
}
RADIO_BAUD = 57600
"""A serial ground-station link without a baud rate: a SiK telemetry radio's default."""
STREAM_BUFFER_LIMIT = 32 * 1024
"""Bytes queued on a TCP/serial transport above which telemetry is dropped."""
UNTRUSTED_RATE_HZ, UNTRUSTED_BURST = 100.0, 200.0
"""Datagrams a second (and burst) a UDP peer not yet trusted may have parsed."""
TRUSTED_RATE_HZ, TRUSTED_BURST = 2000.0, 4000.0
"""The same for a trusted peer: a signed one, or (signing off) the active ground station."""
NEW_PEER_RATE_HZ, NEW_PEER_BURST = 5.0, 10.0
"""New UDP peers admitted a second (and burst); the others' datagrams are dropped unread."""
CHURN_LOG_S = 5.0
"""Evicted and refused peers are logged as one summary line at most this often."""
UDP_RCVBUF_BYTES = 1 << 20
"""Receive buffer asked for a listening UDP socket, so a burst waits instead of being lost."""


class TokenBucket:
    """`rate` events a second with bursts of `burst`: `take(now)` is True if one may pass."""

    __slots__ = ("burst", "rate", "t", "tokens")

    def __init__(self, rate: float, burst: float) -> None:
        self.rate, self.burst = rate, burst
        self.tokens = burst
        self.t: float | None = None

    def take(self, now: float) -> bool:
        """Spend one token if there is one."""
        if self.t is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class EndpointError(ValueError):
    """An endpoint string that cannot be used; the message quotes it and the rule."""


def _explicit_baud(text: str) -> bool:
    """True if a serial endpoint string names its baud rate (`:N` or `?baud=N`)."""
    rest = text.strip().removeprefix("serial:")
    return "?baud=" in rest or rest.rpartition(":")[2].isdigit()


@dataclass(frozen=True, slots=True)
class LinkEndpoint:
    """One configured ground-station link, parsed from a pymavlink-style string."""

    kind: EndpointKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600

    @classmethod
    def parse(cls, text: str) -> LinkEndpoint:
        """Parse a ground-station endpoint with the devices' URL grammar (drivers.transport).

        `udpin:H:P` (or `udp:`), `udpout:H:P`, `tcpin:H:P`, `tcp:H:P`, `serial:DEV[:BAUD]`
        (or `?baud=N`); `[v6]:P` hosts; an empty listening host binds all. One difference:
        a serial link without a baud rate is a telemetry radio, so 57600 (SiK's default)
        rather than the devices' 115200.
        """
        try:
            url = parse_url(text)
        except BadUrlError as exc:
            raise EndpointError("endpoint " + str(exc).removeprefix("bad transport URL ")) \
                from None
        kind = _ALIASES.get(url.scheme)
        if kind is None:
            raise EndpointError(f"endpoint {text!r}: {url.scheme}: is for devices; a ground "
                                "station needs udpin:, udpout:, tcpin:, tcp: or serial:")
        if kind == "serial":
            baud = url.baud if _explicit_baud(text) else RADIO_BAUD
            return cls(kind, device=url.path, baud=baud)
        return cls(kind, host=url.host, port=url.port)

    def __str__(self) -> str:
        """The endpoint in the string form `parse` reads."""
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.kind}:{host}:{self.port}"


class _Sink:
    """The file-like object a pymavlink codec writes packed packets to."""

    def __init__(self, channel: Channel) -> None:
        self._channel = channel

    def write(self, packet: bytes) -> None:
        """Forward one packed packet to the channel's transport and the telemetry log."""
        self._channel.write_packet(packet)


class Channel:
    """One conversation with one peer: codec, send path, stream schedule, statistics."""

    def __init__(
        self,
        name: str,
        write: Callable[[bytes], None],
        signing: Signing,
        source_system: int,
        source_component: int,
        on_message: MessageHandler,
        tlog: TlogWriter | None,
        now: float,
        congested: Callable[[], bool] | None = None,
    ) -> None:
        self.name = name
        self._write = write
        self._on_message = on_message
        self._tlog = tlog
        self._congested = congested
        self.mav = SigningMAVLink(_Sink(self), srcSystem=source_system,
                                  srcComponent=source_component)
        self.mav.robust_parsing = True
        signing.attach(self.mav)
        self.opened_s = now
        self.last_rx_s = now
        self.closed = False
        self.rx_packets = 0
        self.rx_errors = 0
        self.tx_packets = 0
        self.tx_dropped = 0
        self.rate_overrides: dict[int, float] = {}
        """msg id -> Hz set by SET_MESSAGE_INTERVAL on this channel (0 = off)."""
        self.next_due: dict[int, float] = {}
        self.interval_used: dict[int, float] = {}
        self._log_this = True
        self.trusted = False
        """Signed traffic seen (or, signing off, the active ground station): served first."""
        self.budget = TokenBucket(UNTRUSTED_RATE_HZ, UNTRUSTED_BURST)
        self.over_budget = 0
        """Datagrams dropped unread because this peer exceeded its budget."""

    def __repr__(self) -> str:
        """The channel's name."""
        return f"Channel({self.name})"

    def trust(self) -> None:
        """Mark the peer trusted: its larger budget, and never evicted for a newcomer."""
        if not self.trusted:
            self.trusted = True
            self.budget.rate, self.budget.burst = TRUSTED_RATE_HZ, TRUSTED_BURST

    def admit(self, now: float) -> bool:
        """Whether the next datagram may be parsed (the per-source budget, before any work)."""
        if self.budget.take(now):
            return True
        self.over_budget += 1
        return False

    def feed(self, data: bytes, now: float) -> None:
        """Parse received bytes and hand each decoded message to the link."""
        self.last_rx_s = now
        msgs = self.mav.parse_buffer(data) or []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.rx_errors += 1
                continue
            self.rx_packets += 1
            if self._tlog is not None:
                self._tlog.write(bytes(msg.get_msgbuf()), inbound=True)
            self._on_message(self, msg)

    def send(self, msg: Message, log: bool = True) -> bool:
        """Pack (and sign) a message with this channel's sequence number and send it.

        `log` False: the same message has already gone into the telemetry log from another
        channel. True if it was sent (and, with `log`, logged).
        """
        if self.closed:
            return False
        self._log_this = log
        try:
            self.mav.send(msg)
        finally:
            self._log_this = True
        self.tx_packets += 1
        return True

    def send_telemetry(self, msg: Message, log: bool = True) -> bool:
        """Send a stream message unless the transport is backed up (then count a drop)."""
        if self.congested():
            self.tx_dropped += 1
            return False
        return self.send(msg, log)

    def congested(self) -> bool:
        """True when the transport's send buffer is above its limit."""
        return self._congested() if self._congested is not None else False

    def write_packet(self, packet: bytes) -> None:
        """Write one packed packet to the transport and (unless logged already) the tlog."""
        if self._tlog is not None and self._log_this:
            self._tlog.write(packet)
        try:
            self._write(packet)
        except (OSError, RuntimeError) as exc:
            log.debug("gcs_send_failed", channel=self.name, error=str(exc))

    def close(self) -> None:
        """Stop sending on this channel."""
        self.closed = True


class ChannelHost:
    """What an endpoint needs from the link: make a channel for a new peer, forget one."""

    def __init__(self, make: Callable[..., Channel], drop: Callable[[Channel], None],
                 now: Callable[[], float]) -> None:
        self.make = make
        self.drop = drop
        self.now = now


class Endpoint:
    """Base class of the transports: open, serve until cancelled, close."""

    def __init__(self, spec: LinkEndpoint, host: ChannelHost) -> None:
        self.spec = spec
        self.host = host
        self.channels: list[Channel] = []

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) of a listening endpoint, else None."""
        return None

    async def open(self) -> None:
        """Bind or connect; raise OSError naming the endpoint if that fails."""

    async def serve(self) -> None:
        """Run until cancelled (reconnect loops live here)."""
        await asyncio.Event().wait()

    def expire(self, now: float, timeout_s: float) -> None:
        """Forget peers silent for longer than `timeout_s` (UDP listen only)."""

    def close(self) -> None:
        """Release the transport and drop every channel."""
        for ch in list(self.channels):
            self._drop(ch)

    def _add(self, name: str, write: Callable[[bytes], None],
             congested: Callable[[], bool] | None = None) -> Channel:
        ch = self.host.make(name, write, congested)
        self.channels.append(ch)
        return ch

    def _drop(self, ch: Channel) -> None:
        if ch in self.channels:
            self.channels.remove(ch)
        ch.close()
        self.host.drop(ch)


class _Datagrams(asyncio.DatagramProtocol):
    """asyncio datagram protocol forwarding to a UDP endpoint."""

    def __init__(self, on_datagram: Callable[[bytes, tuple[str, int]], None]) -> None:
        self._on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        """Hand one datagram to the endpoint."""
        self._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        """ICMP errors (peer not listening yet) are normal for UDP; note them quietly."""
        log.debug("gcs_udp_error", error=str(exc))


class _DatagramEndpoint(Endpoint):
    """Shared socket handling of the UDP transports: create, local address, close."""

    def __init__(self, spec: LinkEndpoint, host: ChannelHost) -> None:
        super().__init__(spec, host)
        self._transport: asyncio.DatagramTransport | None = None

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The local (host, port) of the socket."""
        if self._transport is None:
            return None
        addr = self._transport.get_extra_info("sockname")
        return (addr[0], addr[1])

    async def _create(self, **addr: tuple[str, int]) -> asyncio.DatagramTransport:
        """The socket, bound (local_addr=) or connected (remote_addr=) to the spec's address."""
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagrams(self._on_datagram), **addr)
        except OSError as exc:
            raise OSError(exc.errno, f"{self.spec}: {exc.strerror}") from exc
        self._transport = transport
        return transport

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Drop every channel and close the socket."""
        super().close()
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class UdpListenEndpoint(_DatagramEndpoint):
    """`udpin:HOST:PORT`: listen, learn a channel per sending address (at most `max_peers`)."""

    def __init__(self, spec: LinkEndpoint, host: ChannelHost, max_peers: int = 8) -> None:
        super().__init__(spec, host)
        self.max_peers = max_peers
        self._peers: dict[tuple[str, int], Channel] = {}
        self._new_peers = TokenBucket(NEW_PEER_RATE_HZ, NEW_PEER_BURST)
        self.churn = {"evicted": 0, "refused": 0, "over_budget": 0}
        """Peers evicted for newcomers, datagrams of peers refused, of peers over budget."""
        self._churn_logged = dict(self.churn)
        self._churn_log_s = -float("inf")

    async def open(self) -> None:
        """Bind the socket (with a large receive buffer)."""
        transport = await self._create(local_addr=(self.spec.host, self.spec.port))
        sock = transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        """Budget first (a dict lookup and a token), then parsing: a flood costs little."""
        peer = (addr[0], addr[1])
        now = self.host.now()
        ch = self._peers.get(peer)
        if ch is not None:
            if ch.admit(now):
                ch.feed(data, now)
            else:
                self.churn["over_budget"] += 1
                self._log_churn(now)
            return
        if not self._new_peers.take(now):
            self.churn["refused"] += 1
            self._log_churn(now)
            return
        if len(self._peers) >= self.max_peers:
            untrusted = [c for c in self._peers.values() if not c.trusted]
            if not untrusted:  # every place is a trusted station's: the newcomer waits
                self.churn["refused"] += 1
                self._log_churn(now)
                return
            self._forget(min(untrusted, key=lambda c: c.last_rx_s), quiet=True)
            self.churn["evicted"] += 1
        ch = self._add(f"{self.spec}<-{peer[0]}:{peer[1]}", self._sender(peer))
        self._peers[peer] = ch
        ch.budget.take(now)
        ch.feed(data, now)
        if ch.rx_packets == 0 and ch.mav.buf_len() == 0:
            self._forget(ch, quiet=True)  # not MAVLink: do not stream to it
            return
        if self.churn["evicted"] == self._churn_logged["evicted"]:
            log.info("gcs_peer_new", channel=ch.name)
        self._log_churn(now)

    def _log_churn(self, now: float) -> None:
        """One line for what was evicted, refused and over budget since the last one."""
        if now - self._churn_log_s < CHURN_LOG_S or self.churn == self._churn_logged:
            return
        delta = {k: v - self._churn_logged[k] for k, v in self.churn.items()}
        self._churn_logged = dict(self.churn)
        self._churn_log_s = now
        log.warning("gcs_peer_churn", endpoint=str(self.spec), peers=len(self._peers), **delta)

    def _sender(self, peer: tuple[str, int]) -> Callable[[bytes], None]:
        transport = self._transport
        assert transport is not None

        def send(packet: bytes) -> None:
            transport.sendto(packet, peer)

        return send

    def _forget(self, ch: Channel, quiet: bool = False) -> None:
        for peer, c in list(self._peers.items()):
            if c is ch:
                del self._peers[peer]
        self._drop(ch)
        if not quiet:
            log.info("gcs_peer_forgotten", channel=ch.name)

    def expire(self, now: float, timeout_s: float) -> None:
        """Forget peers silent for longer than `timeout_s`."""
        for ch in list(self._peers.values()):
            if now - ch.last_rx_s > timeout_s:
                self._forget(ch)

    def close(self) -> None:
        """Close the socket and drop every peer."""
        self._peers.clear()
        super().close()


class UdpOutEndpoint(_DatagramEndpoint):
    """`udpout:HOST:PORT`: send to one fixed peer (streams flow before it ever replies)."""

    def __init__(self, spec: LinkEndpoint, host: ChannelHost) -> None:
        super().__init__(spec, host)
        self._channel: Channel | None = None

    async def open(self) -> None:
        """Create the socket connected to the peer."""
        transport = await self._create(remote_addr=(self.spec.host, self.spec.port))
        self._channel = self._add(str(self.spec), lambda b: transport.sendto(b))

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        if self._channel is not None:
            self._channel.feed(data, self.host.now())

    def close(self) -> None:
        """Close the socket."""
        self._channel = None
        super().close()


class _StreamEndpoint(Endpoint):
    """Shared reader loop of the byte-stream transports (TCP, serial)."""

    async def _pump(self, name: str, reader: asyncio.StreamReader,
                    writer: asyncio.StreamWriter) -> None:
        transport = writer.transport

        def write(b: bytes) -> None:
            if not transport.is_closing():
                transport.write(b)

        def congested() -> bool:
            return transport.get_write_buffer_size() > STREAM_BUFFER_LIMIT

        ch = self._add(name, write, congested)
        log.info("gcs_stream_open", channel=name)
        try:
            while True:
                data = await reader.read(4096)
                if not data:
                    break
                ch.feed(data, self.host.now())
        except (OSError, asyncio.IncompleteReadError) as exc:
            log.info("gcs_stream_error", channel=name, error=str(exc))
        finally:
            self._drop(ch)
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()
            log.info("gcs_stream_closed", channel=name)


class TcpListenEndpoint(_StreamEndpoint):
    """`tcpin:HOST:PORT`: accept connections, one channel each."""

    def __init__(self, spec: LinkEndpoint, host: ChannelHost) -> None:
        super().__init__(spec, host)
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port)."""
        if self._server is None or not self._server.sockets:
            return None
        addr = self._server.sockets[0].getsockname()
        return (addr[0], addr[1])

    async def open(self) -> None:
        """Start listening."""
        try:
            self._server = await asyncio.start_server(self._accept, self.spec.host,
                                                      self.spec.port)
        except OSError as exc:
            raise OSError(exc.errno, f"{self.spec}: {exc.strerror}") from exc

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)
        peer = writer.get_extra_info("peername") or ("?", 0)
        try:
            await self._pump(f"{self.spec}<-{peer[0]}:{peer[1]}", reader, writer)
        finally:
            if task is not None:
                self._tasks.discard(task)

    def close(self) -> None:
        """Stop listening and close every connection."""
        if self._server is not None:
            self._server.close()
            self._server = None
        for task in list(self._tasks):
            task.cancel()
        super().close()


class ReconnectingEndpoint(Endpoint):
    """`tcp:HOST:PORT` or `serial:DEVICE:BAUD`: one outgoing byte stream, kept open.

    The stream and its reconnect policy are the devices' (drivers.transport: `open_stream`
    and `ReconnectingLink`, back-off 0.5 s doubling to 5 s, reset once data flowed); each
    connection is one channel, dropped when the stream goes down.
    """

    def __init__(self, spec: LinkEndpoint, host: ChannelHost) -> None:
        super().__init__(spec, host)
        self._stream: AsyncioByteStream | None = None
        self._channel: Channel | None = None
        self.link = ReconnectingLink(self._open, self._on_data, name=str(spec),
                                     on_state=self._on_state)

    async def _open(self) -> ByteStream:
        stream = await open_stream(str(self.spec))
        if isinstance(stream, AsyncioByteStream):
            self._stream = stream
        return stream

    def _on_state(self, up: bool) -> None:
        if up and self._stream is not None:
            stream = self._stream
            self._channel = self._add(str(self.spec), stream.write_nowait,
                                      lambda: stream.buffered_bytes > STREAM_BUFFER_LIMIT)
            log.info("gcs_stream_open", channel=str(self.spec))
        elif not up:
            if self._channel is not None:
                self._drop(self._channel)
                log.info("gcs_stream_closed", channel=str(self.spec),
                         error=self.link.last_error)
            self._channel, self._stream = None, None

    def _on_data(self, data: bytes, t: float) -> None:
        if self._channel is not None:
            self._channel.feed(data, t)

    async def serve(self) -> None:
        """Connect, pump, reconnect after the back-off, until cancelled."""
        await self.link.run()


def make_endpoint(spec: LinkEndpoint, host: ChannelHost, max_udp_peers: int = 8) -> Endpoint:
    """The transport object for an endpoint spec."""
    if spec.kind == "udpin":
        return UdpListenEndpoint(spec, host, max_udp_peers)
    if spec.kind == "udpout":
        return UdpOutEndpoint(spec, host)
    if spec.kind == "tcpin":
        return TcpListenEndpoint(spec, host)
    return ReconnectingEndpoint(spec, host)
