"""The event log: structlog events as JSON lines to a rotating file, readable on the console.

Every mode change, failsafe, arming and parameter change is an event with its reason.
Each record is one ``write`` to the file, so a kill -9 loses nothing already logged.

Logging can never hurt the daemon (`SafeFileHandler`): a write that fails (a full disk, a
read-only card) is undone to the last whole line, so no line is ever torn; the file is
reopened at most every `RETRY_S`; the records that matter (warnings and above, and the
`KEPT_EVENTS`: announcements, failsafes, task deaths, the safe state) are kept in memory, up
to `PENDING_MAX`, and written in order once the file takes writes again; the rest are
counted and dropped. `problem()` says what is wrong until then (the daemon announces it once,
refuses to arm while it stands, and writes it to status.json).
"""

from __future__ import annotations

import collections
import contextlib
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

import structlog

from autopilot.logfile import CappedAppendFile

LOGGER_ROOTS = ("autopilot", "drivers", "sitl")
"""The packages whose log records go to the event log (and the console)."""

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
           "error": logging.ERROR}


KEPT_EVENTS = frozenset({"announce", "safe_state", "task_died", "daemon_start", "daemon_stop",
                         "statustext", "params_file_corrupt", "logging_degraded"})
"""Events kept in memory while the file cannot be written (besides warnings and above)."""
PENDING_MAX = 2000
RETRY_S = 5.0


class SafeFileHandler(logging.Handler):
    """JSON lines to ``path``, rotated at ``max_bytes`` with ``keep`` old files; never raises.

    See the module docstring for what a failing disk does to it.
    """

    def __init__(self, path: Path, max_bytes: int, keep: int) -> None:
        super().__init__()
        self.path = Path(path)
        self.problem = ""
        self.pending: collections.deque[bytes] = collections.deque()
        self.dropped = 0
        self.written = 0
        self._file = CappedAppendFile(self.path, max_bytes, max(1, int(keep)), retry_s=RETRY_S,
                                      clock=time.monotonic, on_error=self._fail)
        self._file.open()

    def _fail(self, exc: OSError) -> None:
        self.problem = f"event log {self.path.name}: {exc.strerror or exc}"

    def _write_line(self, line: bytes) -> bool:
        """Append one whole line; on failure undo any part of it and say so."""
        if not self._file.append(line):
            return False
        self.written += 1
        if not self.pending:
            self.problem = ""
        return True

    def _flush_pending(self) -> bool:
        while self.pending:
            if not self._write_line(self.pending[0]):
                return False
            self.pending.popleft()
        if self._file.is_open:
            self.problem = ""
        return True

    def retry(self) -> None:
        """Write what was kept, if the file takes writes again (called about once a second)."""
        with self.lock or contextlib.nullcontext():
            if self.pending or not self._file.is_open:
                self._flush_pending()

    def emit(self, record: logging.LogRecord) -> None:
        """Write the record, or keep it (if it matters) until the file takes writes again."""
        try:
            line = (self.format(record) + "\n").encode("utf-8", "replace")
        except Exception:
            self.handleError(record)
            return
        if self._flush_pending() and self._write_line(line):
            return
        if record.levelno >= logging.WARNING or _event_of(record) in KEPT_EVENTS:
            if len(self.pending) >= PENDING_MAX:
                self.pending.popleft()
                self.dropped += 1
            self.pending.append(line)
        else:
            self.dropped += 1

    def close(self) -> None:
        """A last try at what was kept, then close the file."""
        with contextlib.suppress(Exception):
            self.retry()
        self._file.close()
        super().close()


def _event_of(record: logging.LogRecord) -> str:
    msg = record.msg
    return str(msg.get("event", "")) if isinstance(msg, dict) else ""


_file_handler: SafeFileHandler | None = None


def problem() -> str:
    """What is wrong with the event log now ("" when it is being written)."""
    h = _file_handler
    if h is None or not h.problem:
        return ""
    return f"{h.problem} ({len(h.pending)} kept, {h.dropped} dropped)"


def retry() -> None:
    """Try again to write what the event log kept."""
    if _file_handler is not None:
        _file_handler.retry()


def _add_loop_time(clock: Any) -> Any:
    def processor(_: Any, __: str, event: dict[str, Any]) -> dict[str, Any]:
        if clock is not None and "t" not in event:
            event["t"] = round(clock(), 3)
        return event

    return processor


def configure(
    log_dir: Path | None, level: str = "info", rotate_mb: float = 50.0, keep: int = 10,
    console: bool = True, clock: Any = None, file_name: str = "events.jsonl",
    console_format: str = "text",
) -> Path | None:
    """Send structlog events to ``log_dir/file_name`` (JSON lines) and the console.

    ``clock`` (e.g. ``loop.time``) stamps each event with the daemon's time ``t``; the wall
    time goes in ``ts`` for people reading the file. ``console_format="json"`` writes the
    console's events as JSON lines on stdout instead (for journald under systemd), each led
    by its syslog priority (``<3>``) when stdout is the journal's stream.
    """
    global _file_handler
    _file_handler = None
    roots = [logging.getLogger(name) for name in LOGGER_ROOTS]
    closed: set[int] = set()
    for root in roots:
        for h in list(root.handlers):
            root.removeHandler(h)
            if id(h) not in closed:
                closed.add(id(h))
                h.close()
        root.setLevel(_LEVELS[level])
        root.propagate = False
    pre = [
        structlog.contextvars.merge_contextvars,
        structlog.stdlib.add_log_level,
        _add_loop_time(clock),
        structlog.processors.TimeStamper(fmt="iso", key="ts"),
    ]
    path: Path | None = None
    if log_dir is not None:
        with contextlib.suppress(OSError):  # a folder that cannot be made: the handler says so
            log_dir.mkdir(parents=True, exist_ok=True)
        path = log_dir / file_name
        fh = SafeFileHandler(path, int(rotate_mb * 1024 * 1024), keep)
        _file_handler = fh
        fh.setFormatter(structlog.stdlib.ProcessorFormatter(
            processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta,
                        structlog.processors.JSONRenderer(sort_keys=False)],
            foreign_pre_chain=pre))
        for root in roots:
            root.addHandler(fh)
    if console and console_format == "json":
        jh = logging.StreamHandler(sys.stdout)
        jh.setFormatter(_JournalFormatter(
            processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta,
                        structlog.processors.JSONRenderer(sort_keys=False)],
            foreign_pre_chain=pre))
        for root in roots:
            root.addHandler(jh)
    elif console:
        ch = logging.StreamHandler(sys.stderr)
        ch.setFormatter(structlog.stdlib.ProcessorFormatter(
            processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta,
                        structlog.dev.ConsoleRenderer(colors=False)],
            foreign_pre_chain=pre))
        for root in roots:
            root.addHandler(ch)
    structlog.configure(
        processors=[*pre, structlog.stdlib.ProcessorFormatter.wrap_for_formatter],
        logger_factory=structlog.stdlib.LoggerFactory(),
        wrapper_class=structlog.stdlib.BoundLogger,
        cache_logger_on_first_use=False,
    )
    return path


_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3,
             logging.CRITICAL: 2}
"""syslog priorities (sd-daemon(3) prefixes) of the logging levels."""


def _stdout_is_journal() -> bool:
    """True if stdout is the stream systemd connected to the journal ($JOURNAL_STREAM)."""

    dev, _, ino = os.environ.get("JOURNAL_STREAM", "").partition(":")
    try:
        st = os.fstat(sys.stdout.fileno())
    except (OSError, ValueError):
        return False
    return f"{st.st_dev}" == dev and f"{st.st_ino}" == ino


class _JournalFormatter(structlog.stdlib.ProcessorFormatter):
    """JSON lines; prefixed with `<priority>` when journald reads them (`journalctl -p`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._prefix = _stdout_is_journal()

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        if self._prefix:
            return f"<{_PRIORITY.get(record.levelno, 6)}>{line}"
        return line


def get_logger(name: str = "autopilot") -> Any:
    """A structlog logger under the daemon's root."""
    return structlog.get_logger(f"autopilot.{name}" if name != "autopilot" else name)


def close() -> None:
    """Flush and close the log files (later records go nowhere, not to stderr)."""
    global _file_handler
    _file_handler = None
    for name in LOGGER_ROOTS:
        root = logging.getLogger(name)
        for h in list(root.handlers):
            h.flush()
            h.close()
            root.removeHandler(h)
        root.addHandler(logging.NullHandler())
