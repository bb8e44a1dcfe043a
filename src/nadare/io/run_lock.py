"""One run per results directory: an advisory lock file that names its holder.

``run.lock`` holds one JSON line (process id, host, start time, command) while a run
writes into the directory. The lock itself is an ``flock`` on that file, which the
operating system releases when the process ends however it ends (kill -9 included), so a
lock left by a dead process is recognised as stale: its line is still there but nobody
holds the file. Where ``fcntl`` is missing (Windows) the line alone is used and a holder
is taken to be alive if its process id still exists on this host.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger("nadare")

LOCK_NAME = "run.lock"


class LockHeld(RuntimeError):
    """Another live process holds the lock; ``holder`` is its line (pid, host, started)."""

    def __init__(self, path: Path, holder: dict[str, Any]) -> None:
        self.path = path
        self.holder = holder
        super().__init__(f"{path.parent} is in use by {describe_holder(holder)}")


def describe_holder(holder: dict[str, Any]) -> str:
    """'nadare process 1234 on host, started 2026-…Z (nadare run …)'."""
    text = f"nadare process {holder.get('pid', '?')}"
    if holder.get("host"):
        text += f" on {holder['host']}"
    if holder.get("started"):
        text += f", started {holder['started']}"
    if holder.get("command"):
        text += f" ({holder['command']})"
    return text


def _read_holder(fd: int) -> dict[str, Any]:
    os.lseek(fd, 0, os.SEEK_SET)
    raw = os.read(fd, 65536).decode("utf-8", errors="replace").strip()
    if not raw:
        return {}
    try:
        data = json.loads(raw)
    except ValueError:
        return {"pid": "?", "command": f"unreadable lock line {raw[:60]!r}"}
    return data if isinstance(data, dict) else {}


def _pid_alive(pid: Any) -> bool:
    try:
        os.kill(int(pid), 0)
    except (ValueError, TypeError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


class RunLock:
    """The lock of one results directory (``directory/run.lock``)."""

    def __init__(self, directory: Path) -> None:
        self.path = Path(directory) / LOCK_NAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def acquire(self) -> None:
        """Take the lock or raise :class:`LockHeld`; a stale lock is taken over with a
        warning. Raises OSError where the directory is not writable."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            previous = self._lock_or_raise(fd)
        except BaseException:
            os.close(fd)
            raise
        if previous and previous.get("pid") != os.getpid():
            log.warning(
                "%s: took over the lock of %s, which is no longer running",
                self.path.parent,
                describe_holder(previous),
            )
        line = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": datetime.now(UTC).isoformat(timespec="seconds"),
            "command": " ".join(["nadare", *sys.argv[1:]])[:300],
        }
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, (json.dumps(line) + "\n").encode())
        os.fsync(fd)
        self._fd = fd

    def _lock_or_raise(self, fd: int) -> dict[str, Any]:
        """Lock ``fd``; returns the previous holder's line (stale, or empty)."""
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise LockHeld(self.path, _read_holder(fd)) from None
            return _read_holder(fd)
        holder = _read_holder(fd)  # pragma: no cover - Windows
        same_host = holder.get("host") in (None, socket.gethostname())
        if holder and same_host and _pid_alive(holder.get("pid")):
            raise LockHeld(self.path, holder)
        return holder

    def release(self) -> None:
        """Empty the lock line and let go (the file stays: removing a lock file races)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.ftruncate(fd, 0)
        except OSError:  # a full disk must not stop the release
            pass
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def lock_holder(directory: Path) -> dict[str, Any] | None:
    """The line of the live process holding ``directory``'s lock, or None if nobody does
    (no lock file, an empty one, or one left by a process that has ended)."""
    path = Path(directory) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        holder = _read_holder(fd)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return holder or {"pid": "?"}
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        return holder if holder and _pid_alive(holder.get("pid")) else None  # pragma: no cover
    finally:
        os.close(fd)
