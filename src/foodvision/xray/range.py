"""The range line: stripe rows through the look-up tables, four cameras fused on the detector grid.

Per CCD column the sub-pixel stripe row is mapped through LUT_POSITION (X-ray
detector coordinate u') and LUT_PATH (X-ray path length D, eq. 4.33-4.34) of
that camera (section 4.5.3, steps 1-4), interpolating linearly between the two
table rows around the sub-pixel row.  Each camera's (u', D) samples are
resampled onto the integer detector pixels by linear interpolation between
neighbouring columns (a segment is used only when its two columns are less
than ``max_gap`` detector pixels apart: a larger jump is an occlusion edge);
the cameras' values are averaged where they overlap.  Pixels no camera sees
(occluded by the fillet's own flank from every camera) are filled by linear
interpolation along the line when the gap is at most ``max_fill`` pixels and
flagged ``FILLED``; longer gaps stay NaN and are flagged ``UNKNOWN``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from foodvision.xray import _kernels as K

__all__ = ["MEASURED", "FILLED", "UNKNOWN", "RangeMapper", "load_rig_luts"]

MEASURED, FILLED, UNKNOWN = 0, 1, 2


@dataclass(frozen=True, eq=False)
class RangeMapper:
    """LUTs of every CCD and the detector size; maps stripe rows to a fused range line.

    Parameters
    ----------
    luts : dict[str, (position, path)]
        Per camera, LUT_POSITION and LUT_PATH, float arrays of shape (rows, cols).
    n_pixels : int
        X-ray detector pixels.
    max_gap : float
        Largest u' step (detector pixels) between neighbouring CCD columns that
        is interpolated (larger: an occlusion edge).
    max_fill : int
        Longest gap (detector pixels) filled by interpolation along the line.
    """

    luts: dict
    n_pixels: int
    max_gap: float = 4.0
    max_fill: int = 60

    def __post_init__(self) -> None:
        if not self.luts:
            raise ValueError("luts must hold at least one camera")
        clean = {}
        for name, pair in self.luts.items():
            pos, path = (np.ascontiguousarray(np.asarray(a, np.float64)) for a in pair)
            if pos.ndim != 2 or pos.shape != path.shape:
                raise ValueError(f"LUTs of camera {name!r} must be two 2-D arrays of one shape, got "
                                 f"{pos.shape} and {path.shape}")
            clean[name] = (pos, path)
        object.__setattr__(self, "luts", clean)
        if int(self.n_pixels) < 2:
            raise ValueError(f"n_pixels must be >= 2, got {self.n_pixels}")

    def map_camera(self, name: str, rows) -> tuple[np.ndarray, np.ndarray]:
        """(u', D) per column for stripe rows (T, cols) of camera ``name`` (NaN where none)."""
        if name not in self.luts:
            raise KeyError(f"camera {name!r} has no LUTs; known: {sorted(self.luts)}")
        pos, path = self.luts[name]
        r = np.ascontiguousarray(np.asarray(rows, np.float64))
        if r.ndim != 2 or r.shape[1] != pos.shape[1]:
            raise ValueError(f"rows of camera {name!r} must have shape (T, {pos.shape[1]}), got {r.shape}")
        u = np.empty_like(r)
        d = np.empty_like(r)
        K.lut_columns(r, pos, path, u, d)
        return u, d

    def range_lines(self, rows_by_camera: dict) -> tuple[np.ndarray, np.ndarray]:
        """Fused range lines.

        Parameters
        ----------
        rows_by_camera : dict[str, ndarray (T, cols)]
            Sub-pixel stripe rows per camera (NaN: no stripe; a missing camera
            may be left out).

        Returns
        -------
        D : ndarray, shape (T, n_pixels)
            Path length (mm) on the detector grid; NaN where unknown.
        flag : ndarray, shape (T, n_pixels), uint8
            ``MEASURED``, ``FILLED`` or ``UNKNOWN``.
        """
        T = None
        acc = cnt = None
        for name, rows in rows_by_camera.items():
            u, d = self.map_camera(name, rows)
            if T is None:
                T = u.shape[0]
                acc = np.zeros((T, int(self.n_pixels)))
                cnt = np.zeros((T, int(self.n_pixels)))
            elif u.shape[0] != T:
                raise ValueError(f"camera {name!r} has {u.shape[0]} frames, others {T}")
            K.splat_range(u, d, float(self.max_gap), acc, cnt)
        if T is None:
            raise ValueError("rows_by_camera is empty: at least one camera's stripe rows are needed")
        D = np.empty_like(acc)
        flag = np.empty(acc.shape, np.uint8)
        K.fill_gaps(acc, cnt, int(self.max_fill), D, flag)
        return D, flag


def load_rig_luts(rig_json, image_shape=None, height_range_mm=(0.0, 60.0)) -> tuple[dict, dict]:
    """Build every CCD's LUTs from a calibrated rig (``RIG.json`` of ``rig calibrate``).

    Parameters
    ----------
    rig_json : path-like or dict
        ``{"ccd": {name: calib-tsai keys + ncx, nfx, dx, dy}, "xray": calib-linescan keys + pixel_mm}``.
    image_shape : (rows, cols), optional
        CCD image size; default each camera's ``height``/``width`` if present, else (480, 640).
    height_range_mm : (float, float)
        Belt region heights the tables cover.

    Returns
    -------
    luts : dict[str, (position, path)]
    info : dict
        ``n_pixels`` (from the rig if present, else 1280), ``pixel_mm`` and
        ``ccd_source`` (``"ccd_laser_sheet"`` or ``"ccd"``).

    Notes
    -----
    With a misaligned laser sheet the X-ray line that sees a stripe point
    comes ``tick_offset`` ticks after the CCD frame (``RIG.luts.npz``); the
    inspector registers range and X-ray lines tick for tick (offset 0, the
    coplanar rig), see ``docs/inspection.md``.
    """
    from foodvision.camera import LineScanCamera, TsaiCamera, build_ccd_xray_luts  # noqa: PLC0415

    if isinstance(rig_json, (str, os.PathLike)):
        p = Path(rig_json)
        if not p.exists():
            raise FileNotFoundError(f"rig file '{p}' does not exist: run 'foodvision rig calibrate' first")
        try:
            rig = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"rig file '{p}' is not valid JSON: {exc}") from None
    else:
        rig = rig_json
    for k in ("ccd", "xray"):
        if k not in rig:
            raise KeyError(f"rig JSON lacks '{k}': expected the schema of 'rig calibrate' (ccd, xray)")
    xr = LineScanCamera.from_dict(rig["xray"])
    luts = {}
    # a rig calibrated with the laser-sheet (coplanarity) correction stores the cameras whose plane
    # Z_w = 0 is the estimated sheet as ``ccd_laser_sheet`` (docs/rig.md); their LUTs are the
    # corrected ones.  Older files and truth.json have ``ccd`` only.
    cams = rig.get("ccd_laser_sheet") or rig["ccd"]
    for name, d in cams.items():
        cam = TsaiCamera.from_dict(d)
        shape = image_shape or (int(d.get("height", 480)), int(d.get("width", 640)))
        lut = build_ccd_xray_luts(cam, xr, image_shape=shape, height_range_mm=height_range_mm)
        luts[name] = (lut.position, lut.path)
    return luts, {"n_pixels": int(rig["xray"].get("n_pixels", 1280)), "pixel_mm": xr.pixel_mm,
                  "ccd_source": "ccd_laser_sheet" if rig.get("ccd_laser_sheet") else "ccd",
                  "laser_sheet": rig.get("laser_sheet")}
