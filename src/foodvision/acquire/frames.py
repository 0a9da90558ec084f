"""What an acquired frame carries, and the detection of gaps in a stream of frames.

Encoder counts
--------------
On a line the frame-start trigger is the belt encoder (through the camera's line input or
a frame grabber): every frame of ``lines_per_frame`` lines starts ``lines_per_frame``
encoder counts after the previous one.  foodvision therefore derives the encoder count of
a frame's first line from its **block id** (the GigE Vision / USB3 Vision frame counter,
which counts every frame the camera exposed, delivered or not)::

    first_count = count0 + (block_id - block0) * lines_per_frame

where ``block0`` is the first block id seen and ``count0`` the encoder count the line gives
for it (0 by default).  A device that transmits the encoder count itself (chunk data
``ChunkEncoderValue`` / ``ChunkCounterValue``) may pass it as ``first_count`` instead, and
:class:`FrameCounter` then checks it against the block id.  A missing block id means lost
frames: their lines are a **gap**, which the pipelines handle fail-safe (the sorter
rejects the belt region, the inspector the products it touches).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

__all__ = ["Frame", "FrameCounter", "Gap"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Frame:
    """One acquired frame.

    Attributes
    ----------
    block_id : int
        The device's frame counter (GigE Vision block id).
    timestamp_ns : int
        Device timestamp of the frame, ns (0 when the device gives none).
    first_count : int
        Encoder count of the frame's first line (see the module notes).
    image : ndarray, shape (lines, width)
        uint8 for Mono8, uint16 for Mono12/Mono16.
    """

    block_id: int
    timestamp_ns: int
    first_count: int
    image: np.ndarray

    @property
    def n_lines(self) -> int:
        return int(self.image.shape[0])


@dataclass(frozen=True)
class Gap:
    """Frames lost between two delivered ones.

    Attributes
    ----------
    first_block, last_block : int
        Block ids missing (inclusive).
    count0, count1 : int
        Encoder counts of the lost lines (inclusive).
    """

    first_block: int
    last_block: int
    count0: int
    count1: int

    @property
    def frames(self) -> int:
        return self.last_block - self.first_block + 1


class FrameCounter:
    """Encoder counts from block ids, and gap detection, for one camera's stream.

    Parameters
    ----------
    lines_per_frame : int
        Lines (encoder counts) per frame.
    count0 : int
        Encoder count of the first line of block ``block0``.
    block0 : int, optional
        Block id of the first frame after acquisition start, where the device's is known
        (so that losing the very first frame is a gap too); default: the first one seen.
    """

    def __init__(self, lines_per_frame: int, count0: int = 0, block0: int | None = None) -> None:
        if isinstance(lines_per_frame, bool) or int(lines_per_frame) != lines_per_frame or lines_per_frame < 1:
            raise ValueError(f"lines_per_frame must be a positive integer, got {lines_per_frame!r}")
        self.lines_per_frame = int(lines_per_frame)
        self.count0 = int(count0)
        self.block0: int | None = None if block0 is None else int(block0)
        self.last_block: int | None = None if block0 is None else int(block0) - 1
        self.frames = 0
        self.gaps: list[Gap] = []
        self.out_of_order = 0

    @property
    def lost_frames(self) -> int:
        return sum(g.frames for g in self.gaps)

    def count_of(self, block_id: int) -> int:
        """Encoder count of the first line of block ``block_id``."""
        if self.block0 is None:
            raise ValueError("no frame seen yet")
        return self.count0 + (int(block_id) - self.block0) * self.lines_per_frame

    def add(self, block_id: int) -> tuple[int, Gap | None]:
        """Register a delivered frame; return its first encoder count and the gap before it (or None).

        A block id at or below the last one (a device reset or a stale buffer) is
        counted in ``out_of_order`` and raises ``ValueError``: its lines cannot be
        placed on the belt.
        """
        block_id = int(block_id)
        if self.block0 is None:
            self.block0 = self.last_block = block_id
            self.frames = 1
            return self.count0, None
        if block_id <= self.last_block:
            self.out_of_order += 1
            raise ValueError(f"block id {block_id} after {self.last_block}: frame out of order")
        gap = None
        if block_id > self.last_block + 1:
            gap = Gap(self.last_block + 1, block_id - 1, self.count_of(self.last_block + 1),
                      self.count_of(block_id) - 1)
            self.gaps.append(gap)
            logger.warning("frame gap: blocks %d-%d lost (encoder counts %d-%d)", gap.first_block, gap.last_block,
                           gap.count0, gap.count1)
        self.last_block = block_id
        self.frames += 1
        return self.count_of(block_id), gap

    def end(self, last_block_id: int | None) -> Gap | None:
        """Close the stream: frames the device exposed after the last delivered one are a trailing gap.

        ``last_block_id`` is the last block id the acquisition saw (delivered to the
        reader or lost on the way, e.g. a full ring buffer); None or not beyond the last
        delivered one: no gap.
        """
        if last_block_id is None or self.last_block is None or int(last_block_id) <= self.last_block:
            return None
        last = int(last_block_id)
        gap = Gap(self.last_block + 1, last, self.count_of(self.last_block + 1), self.count_of(last + 1) - 1)
        self.gaps.append(gap)
        self.last_block = last
        logger.warning("frame gap at the end of the stream: blocks %d-%d lost (encoder counts %d-%d)",
                       gap.first_block, gap.last_block, gap.count0, gap.count1)
        return gap

    def summary(self) -> dict:
        return {"frames": self.frames, "gaps": len(self.gaps), "lost_frames": self.lost_frames,
                "lost_lines": self.lost_frames * self.lines_per_frame, "out_of_order": self.out_of_order}
