"""An append-only log file that can never hurt the daemon: capped, rotated, never torn.

Both the event log (`autopilot.eventlog`) and the tlog (`autopilot.gcs.tlog`) write through
`CappedAppendFile`: each record is one ``os.write`` on an O_APPEND descriptor; past
``max_bytes`` the file rotates into ``keep`` generations; a write that fails (a full disk, a
read-only card) is truncated back to the last whole record, the file is closed, and it is
reopened no sooner than ``retry_s`` later by the writer's own clock.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path


def rotate_generations(path: Path, keep: int) -> None:
    """Shift a log file's generations: path → path.1 → … → path.<keep>, the oldest dropped
    (with keep 0 the file itself is removed). The caller has closed the file."""
    for i in range(keep - 1, 0, -1):
        src = path.with_name(f"{path.name}.{i}")
        if src.exists():
            os.replace(src, path.with_name(f"{path.name}.{i + 1}"))
    if path.exists():
        if keep:
            os.replace(path, path.with_name(f"{path.name}.1"))
        else:
            os.unlink(path)


class CappedAppendFile:
    """One log file: `append` writes a whole record or nothing, and says which."""

    def __init__(self, path: Path, max_bytes: int, keep: int, *, retry_s: float,
                 clock: Callable[[], float], on_error: Callable[[OSError], None],
                 make_parent: bool = False) -> None:
        self.path = Path(path)
        self.max_bytes = max(1, int(max_bytes))
        self.keep = keep
        self.retry_s = retry_s
        self._clock = clock
        self._on_error = on_error
        self._make_parent = make_parent
        self._fd: int | None = None
        self._failed_t = -float("inf")

    @property
    def is_open(self) -> bool:
        """True while the file takes writes (False after a failure, until it reopens)."""
        return self._fd is not None

    def open(self) -> bool:
        """Open (or create) the file for appending; a failure goes to `on_error`."""
        try:
            if self._make_parent:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            self._fail(exc)
            return False
        return True

    def append(self, record: bytes) -> bool:
        """Write ``record`` whole (rotating first if it would pass the cap), or not at all."""
        if self._fd is None and (self._clock() - self._failed_t < self.retry_s
                                 or not self.open()):
            return False
        assert self._fd is not None
        size = -1
        try:
            size = os.fstat(self._fd).st_size
            if size and size + len(record) > self.max_bytes:
                self._rotate()
                size = 0
            if os.write(self._fd, record) != len(record):
                raise OSError(28, "short write (no space left on device)")
        except OSError as exc:
            if size >= 0 and self._fd is not None:
                with contextlib.suppress(OSError):
                    os.ftruncate(self._fd, size)  # no torn record
            self._fail(exc)
            return False
        return True

    def close(self) -> None:
        """Close the file (a later `append` reopens it)."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None

    def _rotate(self) -> None:
        assert self._fd is not None
        os.close(self._fd)
        self._fd = None
        rotate_generations(self.path, self.keep)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def _fail(self, exc: OSError) -> None:
        self._failed_t = self._clock()
        self.close()
        self._on_error(exc)
