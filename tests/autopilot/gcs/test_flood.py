"""Floods on loopback do not take the boat from its operator.

Each flood is bounded in count and time (at most 20,000 datagrams over at most 4 s, sent from
a thread at a paced rate) and aimed at the real link's UDP port (a `GcsLink` serving the
`FakeVehicle`, with a tlog). Meanwhile an honest ground station on the same port sends one
command every 0.1 s and counts its acknowledgements and its telemetry: at least 95 % of the
commands must be acknowledged and the telemetry must keep at least 80 % of its rate without
the flood.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import development as dialect
from structlog.testing import capture_logs

from tests.helpers.gcs import GcsClient, LinkThread, mavlink
from tests.helpers.signing import KEY

REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
WINDOW_S = 3.0


def _packets(build: Callable[[Any], Any], n: int, sysid: int = 200) -> list[bytes]:
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return [bytes(build(mav).pack(mav)) for _ in range(n)]


class Flood(threading.Thread):
    """Send `packets` round-robin at `rate_hz` to 127.0.0.1:`port` for `seconds`; with
    `ports_per_s` a fresh source port every 1/ports_per_s s (each sends its share)."""

    def __init__(self, port: int, packets: list[bytes], rate_hz: float, seconds: float,
                 ports_per_s: float = 0.0) -> None:
        super().__init__(daemon=True)
        self.port, self.packets, self.rate_hz, self.seconds = port, packets, rate_hz, seconds
        self.ports_per_s = ports_per_s
        self.sent = 0
        self.ports = 0

    def run(self) -> None:
        """Paced sending, in batches of 10 ms."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ports = 1
        per_port = self.rate_hz / self.ports_per_s if self.ports_per_s else float("inf")
        on_port = 0
        start = time.monotonic()
        batch = max(1, int(self.rate_hz / 100))
        while time.monotonic() - start < self.seconds:
            for _ in range(batch):
                if on_port >= per_port:
                    sock.close()
                    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    self.ports += 1
                    on_port = 0
                sock.sendto(self.packets[self.sent % len(self.packets)], ("127.0.0.1", self.port))
                self.sent += 1
                on_port += 1
            ahead = self.sent / self.rate_hz - (time.monotonic() - start)
            if ahead > 0:
                time.sleep(ahead)
        sock.close()


def _session(gcs: GcsClient, seconds: float) -> tuple[int, int, float, list[str]]:
    """Heartbeat at 1 Hz and a REQUEST_MESSAGE every 0.1 s for `seconds`: (commands sent,
    acknowledged, telemetry messages a second, STATUSTEXTs)."""
    sent = acked = telemetry = 0
    texts: list[str] = []
    start = time.monotonic()
    next_cmd = next_beat = start
    while (now := time.monotonic()) - start < seconds:
        if now >= next_beat:
            gcs.heartbeat()
            next_beat += 1.0
        if now >= next_cmd:
            gcs.mav.command_long_send(1, 1, REQUEST_MESSAGE, 0, VERSION, 0, 0, 0, 0, 0, 0)
            sent += 1
            next_cmd += 0.1
        msg = gcs.conn.recv_match(blocking=True, timeout=0.01)
        while msg is not None:
            kind = msg.get_type()
            if kind == "COMMAND_ACK" and msg.command == REQUEST_MESSAGE:
                acked += 1
            elif kind == "STATUSTEXT":
                texts.append(msg.text)
            elif kind in ("ATTITUDE", "GLOBAL_POSITION_INT", "VFR_HUD", "SYS_STATUS"):
                telemetry += 1
            msg = gcs.conn.recv_match(blocking=False)
    end = time.monotonic() + 0.5  # acknowledgements still on their way
    while time.monotonic() < end:
        msg = gcs.conn.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_type() == "COMMAND_ACK" and msg.command == REQUEST_MESSAGE:
            acked += 1
    return sent, acked, telemetry / seconds, texts


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LinkThread]:
    with LinkThread(tlog_path=tmp_path / "run.tlog") as s:
        yield s


@pytest.fixture
def signed_server(tmp_path: Path) -> Iterator[LinkThread]:
    key = tmp_path / "signing.key"
    key.write_text(KEY.hex() + "\n")
    key.chmod(0o600)
    with LinkThread(signing_key_path=key, tlog_path=tmp_path / "run.tlog") as s:
        yield s


def _honest(server: LinkThread, key: bytes | None = None) -> GcsClient:
    gcs = GcsClient(server.port, key=key)
    if key is not None:
        gcs.mav.signing.timestamp = server.call(lambda: server.link.signing.timestamp)
    gcs.heartbeat()
    gcs.wait("HEARTBEAT")
    return gcs


def _served_through(server: LinkThread, gcs: GcsClient, flood: Flood) -> list[str]:
    """Baseline, then the same session under the flood; the operator's share asserted."""
    _, _, base_rate, _ = _session(gcs, WINDOW_S)
    flood.start()
    sent, acked, rate, texts = _session(gcs, WINDOW_S)
    flood.join(timeout=10)
    assert flood.sent >= 0.8 * flood.rate_hz * flood.seconds  # the flood really was sent
    assert acked >= 0.95 * sent, (acked, sent)
    assert rate >= 0.8 * base_rate, (rate, base_rate)
    return texts


def test_param_list_flood_from_one_port(server: LinkThread, tmp_path: Path) -> None:
    """5,000 PARAM_REQUEST_LIST a second from one port (20,000 in all): dropped unread past
    the sender's budget; a tlog with nothing of the flood but its budget."""
    gcs = _honest(server)
    try:
        flood = Flood(server.port, _packets(
            lambda m: m.param_request_list_encode(1, 1), 50), 5000.0, 4.0)
        _served_through(server, gcs, flood)
    finally:
        gcs.close()
    churn = server.call(lambda: dict(server.link.endpoints[0].churn))
    assert churn["over_budget"] >= 0.8 * flood.sent
    assert server.call(lambda: server.link.stats["param_list_limited"]) >= 1
    assert (tmp_path / "run.tlog").stat().st_size < 5_000_000


def test_heartbeat_flood_from_500_new_ports_a_second(server: LinkThread) -> None:
    """5,000 HEARTBEAT a second from 500 new source ports a second for 3 s: the peer table
    stays capped, the operator keeps its place, evictions are logged in a few summary lines."""
    gcs = _honest(server)
    try:
        flood = Flood(server.port, _packets(
            lambda m: m.heartbeat_encode(6, 8, 0, 0, 0), 10), 5000.0, 3.0, ports_per_s=500.0)
        with capture_logs() as logs:
            _served_through(server, gcs, flood)
    finally:
        gcs.close()
    assert flood.ports >= 1000
    ep = server.call(lambda: server.link.endpoints[0])
    assert len(server.call(lambda: list(ep._peers))) <= ep.max_peers
    churn = [e for e in logs if e["event"] == "gcs_peer_churn"]
    new = [e for e in logs if e["event"] in ("gcs_peer_new", "gcs_peer_forgotten")]
    assert 1 <= len(churn) <= 3 and len(new) <= 20, (len(churn), len(new))


def test_unsigned_heartbeat_flood_with_signing_on(signed_server: LinkThread) -> None:
    """With signing on, 10,000 unsigned HEARTBEAT a second (for 2 s) do not starve the
    operator's signed ones: its heartbeats keep arriving (no GCS failsafe)."""
    server = signed_server
    gcs = _honest(server, key=KEY)
    try:
        flood = Flood(server.port, _packets(
            lambda m: m.heartbeat_encode(6, 8, 0, 0, 0), 10, sysid=255), 10000.0, 2.0)
        before = len(server.call(lambda: list(server.vehicle.gcs_heartbeats)))
        _served_through(server, gcs, flood)
        beats = server.call(lambda: list(server.vehicle.gcs_heartbeats))[before:]
    finally:
        gcs.close()
    during = [t for sysid, t in beats if sysid == 255]
    assert len(during) >= 2 * WINDOW_S - 1  # about one a second through both windows
    churn = server.call(lambda: dict(server.link.endpoints[0].churn))
    assert churn["over_budget"] >= 0.8 * flood.sent  # dropped before any parsing


def test_unsigned_param_request_list_is_limited_with_signing_on(
        signed_server: LinkThread) -> None:
    """An unsigned station asking for the whole table 50 times gets it once."""
    server = signed_server
    n_params = len(server.params)
    attacker = GcsClient(server.port, sysid=77)
    try:
        for _ in range(50):
            attacker.mav.param_request_list_send(1, 1)
        values = attacker.collect("PARAM_VALUE", 2.0)
    finally:
        attacker.close()
    assert n_params <= len(values) <= n_params + 5  # one table (and maybe a broadcast)
    assert server.call(lambda: server.link.stats["param_list_limited"]) >= 45


def test_statustext_is_rate_limited_per_kind(server: LinkThread) -> None:
    """2,000 PARAM_SETs of unknown names: a handful of STATUSTEXTs reach the operator, the
    last saying how many like it were held."""
    gcs = _honest(server)
    names = [f"NOPE{i:04d}".encode() for i in range(2000)]
    mav = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    sets = [bytes(mav.param_set_encode(1, 1, n, 1.0, 9).pack(mav)) for n in names]
    try:
        flood = Flood(server.port, sets, 1000.0, 2.0)
        flood.start()
        _, _, _, texts = _session(gcs, 3.0)
        flood.join(timeout=10)
    finally:
        gcs.close()
    unknown = [t for t in texts if "unknown parameter" in t]
    assert 1 <= len(unknown) <= 6, texts
    assert server.call(lambda: server.link.stats["statustext_held"]) >= 50
