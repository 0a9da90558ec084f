"""Observers the sidecar tests run in a child process (importable there: a module of their own)."""

import logging
import os
import time

from foodvision.io.observers import LineObserver
from foodvision.io.sidecar import event_time

logger = logging.getLogger("foodvision.tests.sidecar")


class Collector(LineObserver):
    """Keeps what it receives; ``close()`` returns it (with the child's pid)."""

    def __init__(self, fail_on=None, crash_on=None, slow_s=0.0):
        self.got = []
        self.fail_on, self.crash_on, self.slow_s = fail_on, crash_on, slow_s

    def ready_info(self):
        return {"pid": os.getpid()}

    def _take(self, kind, value):
        if self.slow_s:
            time.sleep(self.slow_s)
        if kind == self.crash_on:
            os._exit(3)
        if kind == self.fail_on:
            raise ValueError(f"cannot take {kind}")
        self.got.append((kind, value, event_time()))

    def run_start(self, meta):
        self._take("run_start", meta)

    def decisions(self, records):
        self._take("decisions", records)

    def reject_image(self, event):
        self._take("reject_image", event)

    def status(self, state):
        self._take("status", state)

    def run_end(self, summary):
        logger.warning("run ended with %d events", len(self.got))
        self._take("run_end", summary)

    def count(self):
        return len(self.got)

    def close(self):
        return {"pid": os.getpid(), "got": self.got}


class Broken(LineObserver):
    """Cannot be built."""

    def __init__(self):
        raise ValueError("port 1 is taken: choose another")
