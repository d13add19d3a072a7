"""Ground-station endpoints on the devices' transports: one URL grammar, one reconnect policy."""

from __future__ import annotations

import os
import socket
import time
import tty

import pytest

from autopilot.gcs import dialect as mavlink
from autopilot.gcs.transport import RADIO_BAUD, EndpointError, LinkEndpoint
from drivers.transport import parse_url
from tests.helpers.gcs import LinkThread


def _heartbeats(data: bytes) -> list[object]:
    msgs = mavlink.MAVLink(None).parse_buffer(data) or []
    return [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]


@pytest.mark.parametrize("text", [
    "udpin:0.0.0.0:14550", "udp::14550", "udpout:[::1]:14550", "tcp://gcs.local:5760",
    "tcpin:127.0.0.1:0", "serial:/dev/ttyUSB0:57600", "serial:///dev/ttyAMA0?baud=115200",
])
def test_ground_station_endpoints_use_the_device_url_grammar(text: str) -> None:
    """What drivers.transport.parse_url reads, the link reads the same way (and prints back)."""
    url = parse_url(text)
    ep = LinkEndpoint.parse(text)
    assert (ep.host, ep.port) == (url.host, url.port)
    if ep.kind == "serial":
        assert (ep.device, ep.baud) == (url.path, url.baud)
    assert LinkEndpoint.parse(str(ep)) == ep


def test_a_serial_ground_station_without_a_baud_rate_is_a_radio() -> None:
    """serial:DEV alone is 57600 (a SiK radio), where a device would default to 115200."""
    assert LinkEndpoint.parse("serial:/dev/ttyUSB1").baud == RADIO_BAUD == 57600
    with pytest.raises(EndpointError, match=r"endpoint 'memory:x': memory: is for devices"):
        LinkEndpoint.parse("memory:x")


def test_tcp_client_endpoint_reconnects_after_the_station_drops_it() -> None:
    """`tcp:` connects out, streams, and after the peer closes reconnects by itself (< 5 s)."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(5.0)
    port = server.getsockname()[1]
    try:
        with LinkThread(endpoints=[f"tcp:127.0.0.1:{port}"]) as s:
            for attempt in range(2):
                conn, _ = server.accept()
                conn.settimeout(3.0)
                got = b""
                while not _heartbeats(got):
                    got += conn.recv(4096)
                conn.close()
                if attempt == 0:
                    assert s.call(lambda: len(s.link.channels)) <= 1
            ep = s.link.endpoints[0]
            assert ep.link.connects == 2 and ep.link.disconnects >= 1  # type: ignore[attr-defined]
    finally:
        server.close()


def test_serial_endpoint_talks_to_a_radio_on_a_pty() -> None:
    """`serial:` opens a real tty (a pty pair standing in for the radio) and streams MAVLink."""
    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    try:
        with LinkThread(endpoints=[f"serial:{path}:57600"]):
            deadline = time.monotonic() + 5.0
            got = b""
            os.set_blocking(master, False)
            while not _heartbeats(got):
                assert time.monotonic() < deadline, "no HEARTBEAT on the serial link"
                try:
                    got += os.read(master, 4096)
                except BlockingIOError:
                    time.sleep(0.05)
            hb = _heartbeats(got)[0]
            assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT  # type: ignore[attr-defined]
    finally:
        os.close(master)
        os.close(slave)
