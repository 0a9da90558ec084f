"""The digital twin of the X-ray + laser rig: renders any :class:`~foodvision.sim.scene.Scene`.

:class:`RigTwin` turns a scene on the belt into what the line acquires at each
encoder tick: one 16-bit X-ray line and one 8-bit frame per CCD, all rendered
with the TRUE models of the rig description.  :func:`simulate_recording` runs
the calibration pass (the model crossing the beams once, section 4.5.1) into a
recording and writes ``truth.json``; :class:`LiveSource` serves the same ticks
through the source interface without touching the disk.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from foodvision._progress import Progress, report
from foodvision.io.recording import MissingFrameError, RecordingWriter, TickData
from foodvision.sim.ccd_render import render_frame
from foodvision.sim.poultry import simulate_fillets
from foodvision.sim.rig import CCD_NAMES, RigDescription, default_rig
from foodvision.sim.scene import CalibrationBlock, realise_model
from foodvision.sim.xray_render import XrayDetector

__all__ = ["RigTwin", "LiveSource", "simulate_recording"]


class RigTwin:
    """The rig twin.

    Parameters
    ----------
    rig : RigDescription, optional
        Defaults to :func:`foodvision.sim.rig.default_rig`.
    seed : int
        Seeds the detector's fixed pattern, the model's manufacturing errors and every noise draw.

    Attributes
    ----------
    rig : RigDescription
    detector : XrayDetector
    rng : numpy.random.Generator
        The noise generator (advance it deterministically by rendering in order).
    """

    def __init__(self, rig: RigDescription | None = None, seed: int = 0) -> None:
        self.rig = rig if rig is not None else default_rig()
        ss = np.random.SeedSequence(int(seed))
        fixed, model, noise = ss.spawn(3)
        self.detector = XrayDetector(self.rig.xray, np.random.default_rng(fixed))
        self._model_rng = np.random.default_rng(model)
        self.rng = np.random.default_rng(noise)

    @property
    def pitch(self) -> float:
        return self.rig.pitch_mm

    def calibration_block(self) -> CalibrationBlock:
        """Manufacture the calibration model placed for the calibration pass."""
        m = self.rig.model
        return realise_model(m, m.back_face_start_mm + m.start_offset_mm, self._model_rng)

    def xray_line(self, scene, tick: int, transmission: Callable | None = None) -> np.ndarray:
        """uint16 (n_pixels,): the X-ray line of ``scene`` at ``tick``."""
        return self.detector.line(scene, tick, self.pitch, self.rng, transmission)

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:
        """(dark, bright) uint16 reference lines."""
        return self.detector.references(self.rng)

    def ccd_frame(self, scene, camera: str, tick: int) -> np.ndarray:
        """uint8 (H, W): the frame of ``camera`` at ``tick``."""
        if camera not in self.rig.ccds:
            raise KeyError(f"camera must be one of {sorted(self.rig.ccds)}, got {camera!r}")
        return render_frame(scene, self.rig.ccds[camera], tick, self.pitch, self.rig.laser, self.rng)

    def tick(self, scene, tick: int, transmission: Callable | None = None) -> TickData:
        """All data of one tick."""
        return TickData(tick, self.xray_line(scene, tick, transmission),
                        {c: self.ccd_frame(scene, c, tick) for c in self.rig.ccds}, [])

    def truth(self, block: CalibrationBlock | None = None) -> dict[str, Any]:
        t = self.rig.truth()
        t["format"] = "foodvision-rig-truth"
        if block is not None:
            t["calibration_model_actual"] = block.truth()
            t["face_ticks"] = self.rig.face_ticks()
        return t


class LiveSource:
    """The live twin as a :class:`foodvision.io.sources.Source` (rendered on demand, nothing on disk).

    Parameters
    ----------
    twin : RigTwin
    scene : Scene
    ticks : range
    transmission : callable, optional
        Transmission model for the X-ray lines (default Beer-Lambert).
    """

    def __init__(self, twin: RigTwin, scene, ticks: range, transmission: Callable | None = None,
                 calibration_model: dict | None = None) -> None:
        if not isinstance(ticks, range):
            raise TypeError(f"ticks must be a range of encoder ticks, got {type(ticks).__name__}")
        self.twin = twin
        self.scene = scene
        self._ticks = ticks
        self.transmission = transmission
        self.rig = twin.rig.public()
        self.calibration_model = calibration_model
        self._xray: np.ndarray | None = None
        self._refs: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def calibration_pass(cls, rig: RigDescription | None = None, seed: int = 0) -> LiveSource:
        """The calibration pass of :func:`simulate_recording`, rendered on demand (nothing on disk).

        The model block is available as ``source.scene`` and the truth as ``source.truth()``.
        """
        twin = RigTwin(rig, seed)
        block = twin.calibration_block()
        return cls(twin, block, range(twin.rig.n_ticks()), calibration_model=twin.rig.model.nominal())

    def truth(self) -> dict[str, Any]:
        """The twin's truth (tests and demos only)."""
        return self.twin.truth(self.scene if isinstance(self.scene, CalibrationBlock) else None)

    @property
    def ticks(self) -> range:
        return self._ticks

    @property
    def cameras(self) -> list[str]:
        return list(self.twin.rig.ccds)

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:
        if self._refs is None:
            self._refs = self.twin.xray_references()
        return self._refs

    def xray_lines(self) -> np.ndarray:
        if self._xray is None:
            self._xray = np.stack([self.twin.xray_line(self.scene, t, self.transmission) for t in self._ticks])
        return self._xray

    def ccd_frame(self, camera: str, tick: int) -> np.ndarray:
        if tick not in self._ticks:
            raise MissingFrameError(camera, tick, f"outside the live source's ticks {self._ticks}")
        return self.twin.ccd_frame(self.scene, camera, tick)

    def __iter__(self) -> Iterator[TickData]:
        for t in self._ticks:
            yield self.twin.tick(self.scene, t, self.transmission)


def simulate_recording(out: str | os.PathLike, *, seed: int = 0, rig: RigDescription | None = None,
                       fillets: int = 0, overwrite: bool = False, progress: Progress | None = None,
                       drop_frames: dict[str, list[int]] | None = None) -> dict[str, Any]:
    """Simulate the calibration pass (and ``fillets`` fillets) into the recording folder ``out``.

    Parameters
    ----------
    out : path-like
        Recording folder to create (see ``docs/recording.md``).
    seed : int
    rig : RigDescription, optional
    fillets : int
        Number of fillets (>= 0) that cross the rig after the calibration pass, rendered by
        :func:`foodvision.sim.poultry.simulate_fillets` into a ``"profiles"`` segment.
    overwrite : bool
        Replace an existing recording.
    progress : callable(done, total), optional
        Called after every calibration tick and every block of the fillet pass
        (:mod:`foodvision._progress`); ``total`` is the number of calibration
        ticks plus one unit per fillet.
    drop_frames : dict camera -> ticks, optional
        Frames to drop (recorded as missing), to exercise the pipelines' error paths.

    Returns
    -------
    dict
        Summary: ``recording``, ``n_ticks``, ``face_ticks``, ``seed``, ``fillets``, ``segments``,
        ``xray_photons`` (the X-ray line's photon budget per pixel and line,
        :meth:`foodvision.sim.rig.XraySpec.photons_per_pixel_line`).
    """
    if int(fillets) < 0:
        raise ValueError(f"fillets must be >= 0, got {fillets}")
    twin = RigTwin(rig, seed)
    block = twin.calibration_block()
    n = twin.rig.n_ticks()
    drop = {c: set(v) for c, v in (drop_frames or {}).items()}
    cams = {c: (s.height, s.width) for c, s in twin.rig.ccds.items()}
    writer = RecordingWriter(out, twin.rig.public(), twin.rig.model.nominal(), overwrite=overwrite)
    try:
        seg = writer.segment("calibration", cameras=cams, n_pixels=twin.rig.xray.n_pixels)
        seg.set_references(*twin.xray_references())
        total = n + (fillets if fillets else 0)
        for t in range(n):
            line = twin.xray_line(block, t)
            frames = {c: (None if t in drop.get(c, ()) else twin.ccd_frame(block, c, t)) for c in CCD_NAMES
                      if c in cams}
            seg.add_tick(line, frames)
            report(progress, t + 1, total)
        seg.meta = {"scene": "calibration_model"}
        if fillets > 0:
            simulate_fillets(writer, twin, int(fillets), twin.rng, progress)
        writer.write_json("truth.json", twin.truth(block))
        path = writer.close()
    except BaseException:
        writer.abort()
        raise
    return {"recording": str(Path(path)), "n_ticks": n, "face_ticks": twin.rig.face_ticks(), "seed": seed,
            "fillets": int(fillets), "segments": [s["name"] for s in writer.manifest["segments"]],
            "xray_photons": twin.rig.xray.photons_per_pixel_line()}
