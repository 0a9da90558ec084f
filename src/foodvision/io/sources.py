"""The source interface: what every pipeline consumes, whatever produces the ticks.

A *source* is a recording on disk (:class:`RecordingSource`), the live twin
(``foodvision.sim.twin.LiveSource``) or, later, a real line.  Pipelines only
use the members of :class:`Source`:

``rig``
    public rig description (dict: sensor constants, detector pitch, encoder pitch).
``calibration_model``
    the calibration model's design (dict) or None.
``ticks``
    the encoder ticks available (a ``range``).
``cameras``
    CCD names.
``xray_lines()``
    uint16 (n_ticks, n_pixels), raw X-ray lines of all ticks.
``xray_references()``
    (dark, bright) uint16 (n_pixels,) each.
``ccd_frame(camera, tick)``
    uint8 (H, W); raises :class:`foodvision.io.recording.MissingFrameError`
    naming camera and tick when the frame does not exist.
``__iter__()``
    :class:`foodvision.io.recording.TickData` per tick, in order; a missing
    frame is None plus a flag, so streams keep running.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any, Protocol, runtime_checkable

import numpy as np

from foodvision.io.recording import MissingFrameError, Recording, TickData

__all__ = ["Source", "RecordingSource", "open_source", "MissingFrameError", "TickData", "flat_field"]


@runtime_checkable
class Source(Protocol):
    rig: dict[str, Any]
    calibration_model: dict[str, Any] | None

    @property
    def ticks(self) -> range: ...

    @property
    def cameras(self) -> list[str]: ...

    def xray_lines(self) -> np.ndarray: ...

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]: ...

    def ccd_frame(self, camera: str, tick: int) -> np.ndarray: ...

    def __iter__(self) -> Iterator[TickData]: ...


class RecordingSource:
    """A :class:`Source` reading one ``"frames"`` segment of a recording on disk.

    Parameters
    ----------
    recording : path-like or Recording
    segment : str, default "calibration"
    """

    def __init__(self, recording: str | os.PathLike | Recording, segment: str = "calibration") -> None:
        self.recording = recording if isinstance(recording, Recording) else Recording(recording)
        self._seg = self.recording.segment(segment)
        self.rig = self.recording.rig
        self.calibration_model = self.recording.calibration_model
        self.segment_name = segment

    @property
    def ticks(self) -> range:
        return self._seg.ticks

    @property
    def cameras(self) -> list[str]:
        return list(self._seg.cameras)

    def xray_lines(self) -> np.ndarray:
        return self._seg.xray_lines()

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:
        return self._seg.xray_references()

    def ccd_frame(self, camera: str, tick: int) -> np.ndarray:
        return self._seg.ccd_frame(camera, tick)

    def __iter__(self) -> Iterator[TickData]:
        return iter(self._seg)


def open_source(path: str | os.PathLike, segment: str = "calibration") -> RecordingSource:
    """Open a recording folder as a :class:`Source`."""
    return RecordingSource(path, segment)


def flat_field(lines: np.ndarray, dark: np.ndarray, bright: np.ndarray) -> np.ndarray:
    """Flat-field X-ray lines: ``T = (I - dark) / (bright - dark)``, float32 transmission in (0, ~1].

    Parameters
    ----------
    lines : ndarray, shape (M, N) or (N,)
        Raw detector values (uint16 ADU).
    dark, bright : ndarray, shape (N,)
        Reference lines.

    Returns
    -------
    ndarray, float32, same shape as ``lines``; values clipped to >= 1e-6 so
    that ``-log`` is finite.
    """
    lines = np.asarray(lines, dtype=np.float32)
    dark = np.asarray(dark, dtype=np.float32)
    bright = np.asarray(bright, dtype=np.float32)
    if dark.shape != lines.shape[-1:] or bright.shape != lines.shape[-1:]:
        raise ValueError(f"dark and bright must have shape ({lines.shape[-1]},) like a line, got {dark.shape} "
                         f"and {bright.shape}")
    span = bright - dark
    if np.any(span <= 0):
        bad = int(np.flatnonzero(span <= 0)[0])
        raise ValueError(f"bright reference must exceed dark at every pixel; pixel {bad} has bright {bright[bad]} "
                         f"<= dark {dark[bad]}: re-acquire the references")
    return np.clip((lines - dark) / span, 1e-6, None)
