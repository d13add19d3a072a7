"""systemd's service notification protocol (sd_notify(3)), spoken over its plain socket.

A service of Type=notify tells systemd it is ready (READY=1), pets the watchdog
(WATCHDOG=1, at least once per WatchdogSec) and describes itself (STATUS=...) by sending
newline-separated assignments as one datagram to the AF_UNIX socket named in $NOTIFY_SOCKET
(a leading "@" is the abstract namespace). systemd documents this protocol as stable and
gives exactly this as the reference implementation; no library is needed.

Without $NOTIFY_SOCKET (not started by systemd, or a test) `Notifier.from_env` returns None
and the daemon sends nothing. A failing send is logged once and never stops the daemon.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

import structlog

log = structlog.get_logger(__name__)


class Notifier:
    """Sends sd_notify messages to one socket; knows the watchdog interval systemd asked for."""

    def __init__(self, address: str, watchdog_usec: int | None = None) -> None:
        if not address or address[0] not in "/@":
            raise ValueError(f"NOTIFY_SOCKET: must be an absolute path or @name (got {address!r})")
        self.address = "\0" + address[1:] if address[0] == "@" else address
        self.watchdog_usec = watchdog_usec
        """Watchdog interval systemd set (WatchdogSec=), in µs; None when it is off."""
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._failing = False
        self.sent = 0

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> Notifier | None:
        """The notifier systemd's environment describes, or None outside systemd."""
        env = os.environ if env is None else env
        address = env.get("NOTIFY_SOCKET", "")
        if not address:
            return None
        usec: int | None = None
        pid = env.get("WATCHDOG_PID", "")
        raw = env.get("WATCHDOG_USEC", "")
        if raw.isdigit() and int(raw) > 0 and (not pid or pid == str(os.getpid())):
            usec = int(raw)
        return cls(address, usec)

    def send(self, *assignments: str) -> bool:
        """Send one datagram of `KEY=value` lines; False (logged once) if it could not go."""
        text = "\n".join(a.replace("\n", " ") for a in assignments)
        try:
            self._sock.sendto(text.encode(), self.address)
        except OSError as exc:
            if not self._failing:
                log.warning("sd_notify_failed", socket=self.address.lstrip("\0"), error=str(exc))
            self._failing = True
            return False
        self._failing = False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> bool:
        """READY=1: start-up is complete (systemctl start returns)."""
        return self.send("READY=1", *([f"STATUS={status}"] if status else []))

    def watchdog(self) -> bool:
        """WATCHDOG=1: the control loop is alive (only sent when systemd asked for it)."""
        return self.send("WATCHDOG=1") if self.watchdog_usec else False

    def status(self, text: str) -> bool:
        """STATUS=...: one line `systemctl status` shows."""
        return self.send(f"STATUS={text}")

    def stopping(self) -> bool:
        """STOPPING=1: the daemon is going to the safe state and exiting."""
        return self.send("STOPPING=1")

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()
