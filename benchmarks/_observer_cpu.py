"""CPU time a line observer takes on the line's thread (the benchmarks' load-independent cost figure)."""

from __future__ import annotations

import time
from typing import Any

_EVENTS = ("run_start", "decisions", "commands", "reject_image", "status", "run_end")


class LineCpu:
    """Wrap an observer: every event it handles adds its :func:`time.thread_time` to :attr:`cpu_s`.

    ``thread_time`` is the calling thread's CPU time: the line thread's own work for the
    observer (in-process: counting and queueing; child process: pickling and writing to the
    pipe), not the time it waits for the interpreter lock.
    """

    def __init__(self, inner: Any) -> None:
        self.inner, self.cpu_s, self.calls = inner, 0.0, 0

    def __getattr__(self, name: str) -> Any:
        fn = getattr(self.inner, name)
        if name not in _EVENTS:
            return fn

        def timed(*args: Any) -> None:
            t0 = time.thread_time()
            try:
                fn(*args)
            finally:
                self.cpu_s += time.thread_time() - t0
                self.calls += 1

        return timed
