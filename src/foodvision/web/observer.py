"""The line-side half of the operator's view: a line observer that only counts and hands over.

Everything here runs on the line's thread, so it does the least: it bins latencies into a
small histogram, copies the running counters, and puts snapshots and reject pictures into a
:class:`~foodvision.web.channel.LossyChannel` (never blocking, never encoding an image).
The web server's thread does the rest (:mod:`foodvision.web.state`).
"""

from __future__ import annotations

import time
from bisect import bisect_left
from collections.abc import Sequence
from typing import Any

from foodvision.io.observers import LineObserver
from foodvision.web.channel import LossyChannel

__all__ = ["WebObserver", "LATENCY_BOUNDS_MS", "INTERVAL_BOUNDS_S"]

#: upper bounds (ms) of the walnut decision-latency histogram (last bin: larger)
LATENCY_BOUNDS_MS = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0)
#: upper bounds (s) of the poultry histogram of wall time between finished products
INTERVAL_BOUNDS_S = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)


def poultry_reason(reason: str) -> str:
    """Short key of an inspector's reject reason (``"2 detection(s)"`` -> ``"detection"``)."""
    r = str(reason)
    if "detection" in r:
        return "detection"
    if r.startswith("incomplete"):
        return "incomplete"
    if "f_XL" in r:
        return "no_f_xl"
    return r.split(":")[0].strip().replace(" ", "_") or "other"


class WebObserver(LineObserver):
    """Line observer feeding a live view through a lossy channel.

    Parameters
    ----------
    channel : LossyChannel, optional
        Where snapshots go (a new one of 64 events by default).
    run_id : str, optional
        Run identifier shown on the page and in the logs (default: the one in
        ``run_start``'s meta, else the run's start time).

    Notes
    -----
    Channel keys: ``run_start`` (``(generation, meta, t)``), ``status`` (the running
    counters plus ``t``, ``latency_counts``), ``summary`` (the final summary); queued
    events: ``("reject", event, t)`` and, poultry, ``("product", record, t)``.
    ``t`` is :func:`time.perf_counter` on the line (:attr:`clock`; in a child process of
    :mod:`foodvision.io.sidecar`, the time the line sent the event).
    """

    #: the line's time of the current event (replaced by :func:`foodvision.io.sidecar.event_time` in a child)
    clock = staticmethod(time.perf_counter)

    def __init__(self, channel: LossyChannel | None = None, *, run_id: str | None = None) -> None:
        self.channel = channel if channel is not None else LossyChannel(64)
        self.run_id = run_id
        self._gen = 0
        self._line = None
        self._reset()

    def _reset(self) -> None:
        self._lat = [0] * (len(LATENCY_BOUNDS_MS) + 1)
        self._lat_sum = 0.0
        self._decisions = {"reject": 0, "accept": 0}
        self._reasons: dict[str, int] = {}
        self._last_t: float | None = None
        self._latest_records: list[Any] = []

    # ------------------------------------------------------------------ events (line thread)
    def run_start(self, meta: dict[str, Any]) -> None:
        self._reset()
        self._gen += 1
        self._line = meta.get("line")
        meta = dict(meta)
        if self.run_id is not None:
            meta.setdefault("run_id", self.run_id)
        meta.setdefault("run_id", time.strftime("%Y%m%dT%H%M%S"))
        self.channel.set("summary", None)
        self.channel.set("status", None)
        t = self.clock()
        self._last_t = t
        self.channel.set("run_start", (self._gen, meta, t))
        if self._line == "poultry":
            self._lat = [0] * (len(INTERVAL_BOUNDS_S) + 1)

    def decisions(self, records: Sequence[Any]) -> None:
        t = self.clock()
        if self._line == "poultry":
            for p in records:
                dec = p.get("decision", "accept")
                self._decisions[dec] = self._decisions.get(dec, 0) + 1
                if dec == "reject":
                    for r in p.get("reasons") or ["other"]:
                        k = poultry_reason(r)
                        self._reasons[k] = self._reasons.get(k, 0) + 1
                if self._last_t is not None:
                    self._lat[bisect_left(INTERVAL_BOUNDS_S, t - self._last_t)] += 1
                    self._lat_sum += t - self._last_t
                self._last_t = t
                self.channel.put(("product", p, t))
        else:
            lat = self._lat
            for d in records:
                ms = getattr(d, "latency_ms", None)
                if ms is not None and ms == ms:
                    lat[bisect_left(LATENCY_BOUNDS_MS, ms)] += 1
                    self._lat_sum += ms / 1e3

    def reject_image(self, event: dict[str, Any]) -> None:
        self.channel.put(("reject", event, self.clock()))

    def status(self, state: dict[str, Any]) -> None:
        snap = dict(state)
        snap["t"] = self.clock()
        snap["latency_counts"] = list(self._lat)
        snap["latency_sum_s"] = self._lat_sum
        if self._line == "poultry":
            snap["decisions_by_kind"] = dict(self._decisions)
            snap["reject_reasons"] = dict(self._reasons)
        self.channel.set("status", snap)

    def run_end(self, summary: dict[str, Any]) -> None:
        self.channel.set("final_latency_counts", (list(self._lat), self._lat_sum))
        if self._line == "poultry":
            self.channel.set("final_reasons", dict(self._reasons))
        self.channel.set("summary", summary)
