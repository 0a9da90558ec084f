"""A line-scan camera as a stream of the sorter's line blocks."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from foodvision.acquire.frames import FrameCounter

__all__ = ["CameraBlockSource", "grab_loop"]

logger = logging.getLogger(__name__)


def grab_loop(camera: Any, *, frames: int | None = None, software_trigger: bool = False, timeout_ms: int = 2000,
              max_timeouts: int = 3, stopped: Callable[[], bool] = lambda: False
              ) -> Iterator[tuple[int, int, np.ndarray]]:
    """The delivered frames of a started camera, ``(block_id, timestamp_ns, image)``.

    Software triggers are kept a few frames ahead of the grabs, so that the device exposes
    and transfers the next frame while this one is handed over.  The loop ends after
    ``frames`` grabs (delivered or not), when ``stopped()`` becomes true, or after
    ``max_timeouts`` grabs in a row that delivered nothing (logged), or when the camera
    reports that its stream ended (``camera.ended``).
    """
    misses = 0
    requested = 0
    ahead = 0
    depth = min(4, max(1, camera.buffers - 1))
    while not stopped() and (frames is None or requested < frames):
        if software_trigger:
            while ahead < depth and (frames is None or requested + ahead < frames):
                camera.trigger(timeout_ms)
                ahead += 1
            ahead -= 1
        requested += 1
        raw = camera.grab(timeout_ms)
        if raw is None:
            if getattr(camera, "ended", False):
                return
            misses += 1
            if misses >= max_timeouts:
                logger.error("camera %s: %d frames in a row not delivered; stream ends", camera.uri, misses)
                return
            continue
        misses = 0
        yield raw


class CameraBlockSource:
    """Line blocks (:class:`foodvision.sorter.stream.LineBlock`) from a configured, started camera.

    Each delivered frame becomes one block whose first tick is the encoder count of its
    first line (:class:`~foodvision.acquire.frames.FrameCounter`).  Lost frames are not
    papered over: the next block simply starts after the gap, and the sorter's stream
    segmenter rejects the gap's belt region (``tick_gap``); the gaps are also counted here
    and logged.

    Parameters
    ----------
    camera : PylonCamera
        Opened, configured (``height`` = lines per block) and started.
    frames : int, optional
        Stop after this many frames were requested (default: run until ``stop()`` or a
        timeout with no frame).
    software_trigger : bool
        Fire a software trigger before each frame (``TriggerSource`` = ``Software``).
    count0 : int
        Encoder count of the first frame's first line.
    clock : callable(count) -> seconds, optional
        Time of an encoder count, s (the digital twin passes its belt's clock);
        default: the device timestamp, or, when the device gives none (0, as pylon's
        emulator), the host's monotonic clock when the frame was delivered.
    timeout_ms : int
        Wait for one frame.
    max_timeouts : int
        Consecutive frames not delivered before the stream ends.
    prefetch : int
        Acquire in a background thread up to this many blocks ahead of the reader
        (0: acquire in the reader's thread).  The thread only triggers and grabs;
        the queue is bounded, so a stalled reader makes the stack drop frames (gaps)
        rather than grow memory.
    lose_frames : iterable of int, optional
        Frames (by delivery order, from 0) to discard at the transport, as a network that
        loses their packets would: the frame counter then sees the block-id gap.  For
        fault tests and benchmarks.
    first_block_id : int, optional
        The device's first block id after acquisition start, where known (pylon's
        emulator: 0), so that a lost first frame is a gap too.
    """

    def __init__(self, camera: Any, *, frames: int | None = None, software_trigger: bool = False, count0: int = 0,
                 clock: Callable[[float], float] | None = None, timeout_ms: int = 2000, max_timeouts: int = 3,
                 prefetch: int = 0, lose_frames: Any = (), first_block_id: int | None = None) -> None:
        if camera.settings is None:
            raise ValueError("camera must be configured (PylonCamera.configure) before it becomes a source")
        if frames is not None and (int(frames) != frames or frames < 1):
            raise ValueError(f"frames must be a positive integer or None, got {frames!r}")
        self.camera = camera
        self.frames = frames
        self.software_trigger = bool(software_trigger)
        self.counter = FrameCounter(camera.settings.height, count0, first_block_id)
        self.clock = clock
        self.timeout_ms = int(timeout_ms)
        self.max_timeouts = int(max_timeouts)
        self.requested = 0
        self._stop = False
        if int(prefetch) != prefetch or prefetch < 0:
            raise ValueError(f"prefetch must be a non-negative integer, got {prefetch!r}")
        self.prefetch = int(prefetch)
        self.lose_frames = {int(k) for k in lose_frames}
        self.lost_on_purpose = 0

    def stop(self) -> None:
        self._stop = True

    def summary(self) -> dict[str, Any]:
        out = {"uri": self.camera.uri, **self.counter.summary(), "failed_grabs": self.camera.failed_grabs,
               "lost_on_purpose": self.lost_on_purpose}
        if hasattr(self.camera, "acquisition_stats"):      # acquired by a child process
            out.update(self.camera.acquisition_stats())
        return out

    def _t_end(self, count1: int, ts_ns: int) -> float:
        if self.clock is not None:
            return float(self.clock(count1))
        return ts_ns * 1e-9 if ts_ns else time.monotonic()

    def _raw(self) -> Iterator[tuple[int, int, np.ndarray]]:
        for raw in grab_loop(self.camera, frames=self.frames, software_trigger=self.software_trigger,
                             timeout_ms=self.timeout_ms, max_timeouts=self.max_timeouts,
                             stopped=lambda: self._stop):
            self.requested += 1
            yield raw

    def _blocks(self) -> Iterator[Any]:
        from foodvision.sorter.stream import LineBlock

        index = 0
        for k, raw in enumerate(self._raw()):
            if k in self.lose_frames:
                self.lost_on_purpose += 1
                continue
            block_id, ts, img = raw
            try:
                first, _gap = self.counter.add(block_id)
            except ValueError as exc:       # out-of-order block id: cannot be placed on the belt
                logger.error("camera %s: %s", self.camera.uri, exc)
                continue
            if img.ndim != 2:
                logger.error("camera %s: block %d is not a grey image (shape %s); its lines become a gap",
                             self.camera.uri, block_id, img.shape)
                continue
            if img.dtype != np.uint8:
                # Mono12/Mono16: the sorter's backlit grey levels are 8-bit
                img = (img >> (self.camera.settings.bits - 8)).astype(np.uint8)
            n = img.shape[0]
            yield LineBlock(first, img, self._t_end(first + n - 1, ts), index)
            index += 1
        # frames acquired after the last delivered one and lost on the way (a child process's
        # full ring buffer) are a gap too, not a silent end
        self.counter.end(getattr(self.camera, "last_block_id", None))

    def __iter__(self) -> Iterator[Any]:
        if self.prefetch == 0:
            yield from self._blocks()
            return
        import queue
        import threading

        q: queue.Queue = queue.Queue(maxsize=self.prefetch)
        end = object()
        errors: list[BaseException] = []

        def run() -> None:
            try:
                for b in self._blocks():
                    q.put(b)
            except BaseException as exc:  # noqa: BLE001 - handed to the reader
                errors.append(exc)
            finally:
                q.put(end)

        t = threading.Thread(target=run, name="camera-acquisition", daemon=True)
        t.start()
        try:
            while True:
                b = q.get()
                if b is end:
                    break
                yield b
        finally:
            self._stop = True
            while t.is_alive():
                try:
                    q.get(timeout=0.1)
                except queue.Empty:
                    pass
            t.join(timeout=5)
        if errors:
            raise errors[0]
