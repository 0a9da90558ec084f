"""One writer per output: a lock file that names its holder.

:class:`WriterLock` takes an exclusive ``flock`` on ``PATH.lock`` and writes the
holder into it (pid, host, start time, command line).  A second writer gets a
:class:`LockedError` that names the holder.  The operating system releases the
lock when its holder dies (``kill -9`` included), so the file of a dead writer
is a *stale* lock: the next writer takes it over and says so (logged at WARNING
and kept in :attr:`WriterLock.stale`).  On a clean release the lock file is
removed.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["WriterLock", "LockedError", "pid_alive", "lock_path"]

_log = logging.getLogger(__name__)


class LockedError(RuntimeError):
    """Another live process holds the lock."""

    def __init__(self, message: str, holder: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.holder = holder or {}


def pid_alive(pid: int) -> bool:
    """True if a process with this pid exists on this machine."""
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError):
        return False
    return True


def lock_path(path: str | os.PathLike) -> Path:
    """The lock file of ``path``: ``PATH.lock``."""
    p = Path(path)
    return p.with_name(p.name + ".lock")


def _describe(h: dict[str, Any]) -> str:
    return (f"pid {h.get('pid', '?')} on host {h.get('host', '?')}, started {h.get('started', '?')}"
            + (f" ({h['command']})" if h.get("command") else ""))


class WriterLock:
    """Exclusive lock of one output (a log, a folder) by one process.

    Parameters
    ----------
    path : path-like
        The output to protect; the lock file is ``PATH.lock`` beside it.
    what : str
        What the output is, for messages ("audit log", "inspection folder").

    Attributes
    ----------
    stale : dict or None
        The holder named in a lock file left by a writer that died, taken over.
    holder : dict
        This process's entry (pid, host, started, command).
    """

    def __init__(self, path: str | os.PathLike, what: str = "output") -> None:
        self.target = Path(path)
        self.path = lock_path(path)
        self.what = what
        self.stale: dict[str, Any] | None = None
        self.holder: dict[str, Any] = {}
        self._fd: int | None = None

    def acquire(self) -> WriterLock:
        """Take the lock; raise :class:`LockedError` naming the holder if another process has it."""
        import fcntl

        for _ in range(20):
            fd = os.open(str(self.path), os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self._read(fd)
                os.close(fd)
                raise LockedError(f"{self.what} '{self.target}' is being written by another process "
                                  f"({_describe(holder)}; lock file {self.path}): wait for it to finish, or "
                                  "write elsewhere", holder) from None
            # the file may have been removed (released) between our open and our lock: lock the one on disk
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            old = self._read(fd)
            if old:
                self.stale = old
                alive = (old.get("host") == socket.gethostname() and isinstance(old.get("pid"), int)
                         and pid_alive(old["pid"]))
                _log.warning("taking over the stale lock of %s '%s' left by %s (%s)", self.what, self.target,
                             _describe(old), "that process is gone" if not alive else
                             "that pid is alive again but does not hold the lock: another process")
            self.holder = {"pid": os.getpid(), "host": socket.gethostname(),
                           "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                           "command": " ".join(os.path.basename(a) if i == 0 else a
                                               for i, a in enumerate(sys.argv))[:300]}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(self.holder) + "\n").encode(), 0)
            os.fsync(fd)
            self._fd = fd
            return self
        raise LockedError(f"could not lock {self.what} '{self.target}' (lock file {self.path} keeps changing)")

    @staticmethod
    def _read(fd: int) -> dict[str, Any]:
        try:
            data = os.pread(fd, 4096, 0)
            h = json.loads(data) if data.strip() else {}
            return h if isinstance(h, dict) else {}
        except (OSError, ValueError):
            return {"unreadable": True}

    def release(self) -> None:
        """Remove the lock file and release the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)   # still holding the lock: a waiting writer re-checks the inode
        os.close(self._fd)
        self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> WriterLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
