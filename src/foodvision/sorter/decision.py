"""The sorter's decision on one object (:class:`Decision`), also the body of its audit record."""

from __future__ import annotations

from dataclasses import dataclass

from foodvision.sorter.ejector import FireCommand

__all__ = ["Decision"]


@dataclass
class Decision:
    """The sorter's decision on one object (also its audit record)."""

    fragment_id: int
    tick0: int
    tick1: int
    col0: int
    col1: int
    centroid: tuple[float, float]
    area_px: int
    score: float | None
    decision: str            # "reject", "accept" or "unejectable" (detected after its open tick)
    reason: str              # "shell", "meat" or a fail-safe reason
    parts: int = 1
    part_scores: list[float] | None = None
    command: FireCommand | None = None
    latency_ms: float = 0.0
    late: bool = False
    flags: list[str] | None = None

