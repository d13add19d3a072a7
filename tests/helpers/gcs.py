"""Test support for the ground-station link: the link in a thread, a mavutil client.

The link runs on its own event loop in a background thread, exactly as in the daemon; the
client is pymavlink's mavutil (process-wide dialect state is fine in tests) talking to it
over real UDP sockets on 127.0.0.1. No tests live here.
"""

from __future__ import annotations

import asyncio
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from pathlib import Path
from typing import Any, TypeVar

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from autopilot.gcs.link import GcsLink
from autopilot.params import ParamStore
from tests.helpers.fake_vehicle import FakeVehicle

T = TypeVar("T")
mavlink = mavutil.mavlink
WAIT_S = 5.0
"""Generous wait for any single expected message."""


class LinkThread:
    """A GcsLink serving a FakeVehicle on its own event loop in a background thread."""

    def __init__(self, vehicle: FakeVehicle | None = None, params: ParamStore | None = None,
                 endpoints: Iterable[str] = ("udpin:127.0.0.1:0",), **kwargs: Any) -> None:
        self.vehicle = vehicle or FakeVehicle()
        self.params = params or ParamStore()
        self.loop = asyncio.new_event_loop()
        self.link = GcsLink(self.vehicle, self.params, list(endpoints), **kwargs)
        if self.vehicle.announce is None:  # as the daemon wires its core's announcements
            self.vehicle.announce = self.link.send_statustext
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="gcs-link-test", daemon=True)

    def _main(self) -> None:
        asyncio.set_event_loop(self.loop)
        try:
            self.loop.run_until_complete(self._serve())
        except BaseException as exc:  # reported by start()/stop()
            self._error = exc
            self._ready.set()
        finally:
            self.loop.close()

    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        async with self.link:
            self._ready.set()
            await self._stop.wait()

    def start(self) -> LinkThread:
        """Start the link and wait until its endpoints are bound."""
        self._thread.start()
        assert self._ready.wait(WAIT_S), "link did not start"
        if self._error is not None:
            raise self._error
        return self

    def stop(self) -> None:
        """Stop the link (closes sockets, the tlog, persists signing) and join the thread."""
        if self._stop is not None and self._thread.is_alive():
            self.loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(WAIT_S)
        assert not self._thread.is_alive(), "link did not stop"

    @property
    def port(self) -> int:
        """The UDP port of the first (listening) endpoint."""
        addr = self.link.local_address(0)
        assert addr is not None
        return addr[1]

    def call(self, fn: Callable[[], T]) -> T:
        """Run `fn` on the link's loop thread and return its result."""
        fut: Future[T] = Future()

        def run() -> None:
            try:
                fut.set_result(fn())
            except BaseException as exc:
                fut.set_exception(exc)

        self.loop.call_soon_threadsafe(run)
        return fut.result(WAIT_S)

    def __enter__(self) -> LinkThread:
        """Start."""
        return self.start()

    def __exit__(self, *exc: object) -> None:
        """Stop."""
        self.stop()


class GcsClient:
    """A ground station made of pymavlink's mavutil, sending to the link's UDP port."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190,
                 key: bytes | None = None, link_id: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=compid,
            dialect="development")
        self.mav = self.conn.mav
        self.inbox: deque[Any] = deque(maxlen=5000)
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, link_id=link_id,
                                    allow_unsigned_callback=lambda mav, msg_id: True)

    def heartbeat(self) -> None:
        """Send a GCS heartbeat."""
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _matches(self, msg: Any, mtype: str | list[str],
                 cond: Callable[[Any], bool] | None) -> bool:
        types = [mtype] if isinstance(mtype, str) else mtype
        return msg.get_type() in types and (cond is None or cond(msg))

    def _receive(self, timeout: float) -> Any:
        """The next message from the socket (None after `timeout`), kept in the inbox."""
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is not None and msg.get_type() != "BAD_DATA":
            self.inbox.append(msg)
            return msg
        return None

    def wait(self, mtype: str | list[str], timeout: float = WAIT_S,
             cond: Callable[[Any], bool] | None = None) -> Any:
        """The oldest unread message of `mtype` (matching `cond`), or fail after `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            for msg in self.inbox:
                if self._matches(msg, mtype, cond):
                    self.inbox.remove(msg)
                    return msg
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {mtype} within {timeout} s")
            self._receive(min(left, 0.5))

    def collect(self, mtype: str | list[str], seconds: float,
                cond: Callable[[Any], bool] | None = None) -> list[Any]:
        """Every unread message of `mtype` (matching `cond`) arriving within `seconds`."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self._receive(min(left, 0.2))
        out = [m for m in self.inbox if self._matches(m, mtype, cond)]
        for m in out:
            self.inbox.remove(m)
        return out

    def drain(self, seconds: float = 0.2) -> None:
        """Read for `seconds`, then forget everything unread."""
        self.collect("__none__", seconds)
        self.inbox.clear()

    def command(self, command: int, *params: float, target_component: int = 1) -> Any:
        """Send COMMAND_LONG and return its COMMAND_ACK."""
        p = [*params, *[0.0] * (7 - len(params))]
        self.mav.command_long_send(1, target_component, command, 0, *p)
        return self.wait("COMMAND_ACK", cond=lambda m: m.command == command)

    def close(self) -> None:
        """Close the socket."""
        self.conn.close()


def read_tlog(path: Path) -> list[Any]:
    """Every message in a .tlog, read back with mavutil."""
    log = mavutil.mavlink_connection(str(path), dialect="development")
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    log.close()
    return out
