"""A constant-memory latency distribution (:class:`LatencyHistogram`) for the sorter's decisions."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LatencyHistogram"]


class LatencyHistogram:
    """Constant-memory latency distribution (0.05 ms bins up to ``max_ms``; larger values in the last bin)."""

    def __init__(self, max_ms: float = 2000.0, bin_ms: float = 0.05) -> None:
        self.bin_ms = float(bin_ms)
        self.counts = np.zeros(int(max_ms / bin_ms) + 1, np.int64)
        self.max_seen = 0.0

    def add(self, ms: float) -> None:
        if not math.isfinite(ms):
            return
        self.counts[min(int(max(ms, 0.0) / self.bin_ms), self.counts.size - 1)] += 1
        self.max_seen = max(self.max_seen, ms)

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def quantile(self, q: float) -> float:
        """Upper edge of the bin holding the ``q`` quantile (ms); NaN if empty."""
        n = self.n
        if n == 0:
            return float("nan")
        k = int(np.searchsorted(np.cumsum(self.counts), math.ceil(q * n)))
        return min((k + 1) * self.bin_ms, self.max_seen)
