"""A bounded, lossy channel from a line's thread to a reader thread: the writer never waits.

Two kinds of slot:

* a **queue** of events (``put``): bounded; when full, the oldest event is dropped and
  counted (``dropped``): a slow reader skips events, the writer never blocks;
* **latest values** (``set``): one value per key, replaced by the next one (running
  counters, the final summary): a reader always sees the newest, never a backlog.

Both rely on operations that are atomic in CPython (``deque.append`` with ``maxlen``,
``deque.popleft``, one dict item assignment): no lock is ever taken, so the writer
cannot be held up by a reader holding one.
"""

from __future__ import annotations

from collections import deque
from typing import Any

__all__ = ["LossyChannel"]


class LossyChannel:
    """Bounded, lossy, lock-free single-writer channel.

    Parameters
    ----------
    maxlen : int
        Capacity of the event queue (>= 1); older events are dropped beyond it.

    Attributes
    ----------
    offered : int
        Events put (kept or dropped).
    dropped : int
        Events dropped because the queue was full when they came.
    """

    def __init__(self, maxlen: int = 64) -> None:
        if not isinstance(maxlen, int) or maxlen < 1:
            raise ValueError(f"maxlen must be an integer >= 1, got {maxlen!r}")
        self._q: deque[Any] = deque(maxlen=maxlen)
        self._latest: dict[str, Any] = {}
        self.offered = 0
        self.dropped = 0

    @property
    def maxlen(self) -> int:
        return int(self._q.maxlen or 0)

    def put(self, item: Any) -> None:
        """Queue ``item``; never blocks (the oldest event is dropped when the queue is full)."""
        if len(self._q) >= self.maxlen:
            self.dropped += 1
        self._q.append(item)
        self.offered += 1

    def set(self, key: str, value: Any) -> None:
        """Replace the latest value of ``key``."""
        self._latest[key] = value

    def latest(self, key: str, default: Any = None) -> Any:
        """The latest value of ``key`` (``default`` if none was set)."""
        return self._latest.get(key, default)

    def drain(self, limit: int | None = None) -> list[Any]:
        """Take the queued events, oldest first (at most ``limit``)."""
        out = []
        while self._q and (limit is None or len(out) < limit):
            try:
                out.append(self._q.popleft())
            except IndexError:      # emptied meanwhile
                break
        return out

    def __len__(self) -> int:
        return len(self._q)
