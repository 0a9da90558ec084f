"""The walnut twin seen through a camera stack: pre-rendered blocks served by pylon's emulator.

:class:`CameraFedLine` renders the simulated conveyor's blocks (in the order and with the
feeder run-out of :func:`foodvision.sorter.simulate.simulate_sort`) into an image folder
before the belt starts, points the emulated camera's image-file feed at it, and then hands
the sorter each block *as the camera delivered it* (block id, encoder count from the
frame counter, image bytes through the pylon stack).  Truth and valves stay the
simulator's, so the run is accounted exactly as a direct one: with no frame lost, its
decisions equal those of the same frames read directly (tested).  The twin's own
``dropped`` fault is replaced by the camera stack's: a frame the stack loses is a block-id
gap, handled fail-safe by the sorter.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CameraFedLine"]


class CameraFedLine:
    """A :class:`~foodvision.sim.walnut_line.SimulatedLine` whose blocks reach the sorter through a camera.

    Parameters
    ----------
    line : SimulatedLine
        Fresh (nothing imaged yet); its ``bad_block_rate`` must be 0.
    seconds : float
        Feeder time, s, as given to ``simulate_sort``.
    camera_uri : str
        An emulated pylon device (``pylon://emulator``).
    folder : path-like, optional
        Image folder for the feed (default: a temporary folder, removed by :meth:`close`).
    lose_frames : iterable of int, optional
        Frames (by delivery order) lost at the transport (see
        :class:`~foodvision.acquire.source.CameraBlockSource`): a forced gap for tests and
        benchmarks.
    prefetch : int
        Blocks acquired ahead of the sorter by the acquisition thread.
    via : {"camera", "files"}
        ``"files"`` reads the same frames straight from the feed folder (a recording of
        them) instead of through the camera stack: the reference the camera path is
        compared with.
    acquisition : {"process", "thread"}
        ``"process"``: the device is opened and grabbed by a child process, which hands the
        frames over through a shared-memory ring
        (:class:`~foodvision.acquire.process.ProcessCamera`; the twin's triggers wait for
        the sorter when the ring is full, as its belt would); ``"thread"``: opened in this
        process, grabbed by a background thread (``prefetch`` frames ahead).
    """

    def __init__(self, line: Any, seconds: float, camera_uri: str = "pylon://emulator", *,
                 folder: str | os.PathLike | None = None, lose_frames: Any = (), prefetch: int = 8,
                 via: str = "camera", acquisition: str = "process") -> None:
        import tifffile

        from foodvision.acquire import CameraSettings
        from foodvision.acquire.process import fastest_settings
        from foodvision.acquire.pylon import PylonCamera
        from foodvision.acquire.source import CameraBlockSource

        if via not in ("camera", "files"):
            raise ValueError(f"via must be 'camera' or 'files', got {via!r}")
        if acquisition not in ("process", "thread"):
            raise ValueError(f"acquisition must be 'process' or 'thread', got {acquisition!r}")
        if line.imaged_ticks != 0:
            raise ValueError("line must be fresh: nothing imaged yet")
        if line.config.bad_block_rate:
            raise ValueError(f"line.config.bad_block_rate must be 0 through a camera (the stack's own frame loss is "
                             f"the fault), got {line.config.bad_block_rate}")
        self.line = line
        self.config = line.config
        self._own = folder is None
        self.folder = Path(tempfile.mkdtemp(prefix="twin-feed-")) if folder is None else Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        c = line.config
        n_blocks = int(math.ceil(float(seconds) * c.line_rate_hz / c.block_lines))
        self._truth: list[list[Any]] = []
        self._imaged: list[int] = []
        shape = None
        i = 0
        while True:                      # the loop of simulate_sort, rendering ahead of the belt
            if i == n_blocks:
                line.stop_feeder()
            if i >= n_blocks and line.empty:
                break
            i += 1
            b = line.next_block()
            shape = b.image.shape
            tifffile.imwrite(self.folder / f"block-{len(self._imaged):08d}.tiff", np.ascontiguousarray(b.image))
            self._imaged.append(line.imaged_ticks)
            self._truth.append(line.take_truth(before_tick=line.imaged_ticks))
        self._rest = line.take_truth()
        self.n_blocks = len(self._imaged)
        self.render_seconds = line.render_seconds
        self.faults = line.faults
        self.via = via
        self._pending = None
        self._k = 0
        self._imaged_now = 0
        if via == "files":
            self.camera = None
            self.source = None
            self._it = (self._read(k) for k in range(self.n_blocks))
            return
        settings = CameraSettings(width=int(shape[1]), height=int(shape[0]), pixel_format="Mono8",
                                  trigger_source="Software")
        if acquisition == "process":
            from foodvision.acquire.process import AcquisitionSpec, ProcessCamera

            spec = AcquisitionSpec(camera_uri, settings, frames=self.n_blocks, software_trigger=True,
                                   image_feed=str(self.folder), fastest=True, wait_for_reader=True)
            self.camera = ProcessCamera(spec).open()
            self.source = CameraBlockSource(self.camera, clock=line.time_of_tick, lose_frames=lose_frames,
                                            first_block_id=0)
        else:
            self.camera = PylonCamera(camera_uri).open()
            # the shortest exposure and the highest frame rate the device allows: the triggers pace it,
            # and it must never be what limits a run that goes as fast as the sorter can
            self.camera.configure(fastest_settings(self.camera, settings))
            self.camera.set_image_feed(self.folder)
            self.camera.start("one_by_one")
            self.source = CameraBlockSource(self.camera, frames=self.n_blocks, software_trigger=True,
                                            clock=line.time_of_tick, prefetch=prefetch, lose_frames=lose_frames,
                                            first_block_id=0)
        self._it = iter(self.source)

    def _read(self, k: int):
        import tifffile

        from foodvision.sorter.stream import LineBlock

        img = tifffile.imread(self.folder / f"block-{k:08d}.tiff")
        tick0 = k * self.config.block_lines
        return LineBlock(tick0, img, float(self.line.time_of_tick(tick0 + img.shape[0] - 1)), k)

    def __getattr__(self, name: str) -> Any:
        # the belt's physics (time_of_tick, tick_at_time, config...) are the simulated line's
        if name.startswith("_") or name in ("line",):
            raise AttributeError(name)
        return getattr(self.line, name)

    # the SimulatedLine members simulate_sort uses
    def stop_feeder(self) -> None:
        pass

    @property
    def empty(self) -> bool:
        return self._k >= self.n_blocks

    @property
    def imaged_ticks(self) -> int:
        return self._imaged_now

    def next_block(self):
        """The next block as the camera delivered it (None: its frame was lost; the next one's
        encoder count then leaves a tick gap)."""
        k = self._k
        self._k += 1
        self._imaged_now = self._imaged[k]
        lines = self.config.block_lines
        if self._pending is None:
            self._pending = next(self._it, None)
        b = self._pending
        if b is not None and b.tick0 < (k + 1) * lines:     # the frame of this block arrived
            self._pending = None
            return b
        return None

    def take_truth(self, before_tick: int | None = None) -> list[Any]:
        if before_tick is None:
            out = [f for t in self._truth for f in t] + self._rest
            self._truth, self._rest = [], []
            return out
        k = self._k - 1
        out = self._truth[k] if 0 <= k < len(self._truth) else []
        if 0 <= k < len(self._truth):
            self._truth[k] = []
        return out

    def execute(self, commands):
        return self.line.execute(commands)

    def describe(self) -> dict[str, Any]:
        if self.source is None:
            return {**self.line.describe(), "camera": None}
        return {**self.line.describe(), "camera": {**self.source.summary(), "device": self.camera.device}}

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()
        if self._own:
            shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> CameraFedLine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
