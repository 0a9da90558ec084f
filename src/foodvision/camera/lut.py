"""Direct mapping from CCD pixels to the X-ray detector (sections 4.4, 4.5.3).

A CCD pixel on the laser stripe images a point of the laser plane Z_w = 0, so
``pixel -> (Xw, Yw)`` is undistortion plus a plane homography
(:meth:`TsaiCamera.unproject_to_plane`); then ``u' = xray.project(Xw, Yw)``
(eq. 4.22) and ``D = xray.path_length(Xw, Yw)`` (eq. 4.33-4.34).  The tables
hold those numbers for every CCD pixel so the run-time pipeline only looks
them up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from foodvision._validation import as_float_array
from foodvision.camera import _kernels as K
from foodvision.camera.linescan import LineScanCamera
from foodvision.camera.tsai_model import TsaiCamera

__all__ = ["CcdXrayLuts", "build_ccd_xray_luts", "build_ccd_xray_luts_numpy"]


@dataclass(frozen=True, eq=False)
class CcdXrayLuts:
    """Per-CCD-pixel look-up tables, each float32 of ``image_shape`` (rows, cols).

    Attributes
    ----------
    position : ndarray
        LUT_POSITION: X-ray detector coordinate u' (sub-pixel, detector px).
    path : ndarray
        LUT_PATH: X-ray path length D from the surface point to the belt, mm.
    height : ndarray
        Surface height ``-Yw`` of the laser-plane point the pixel sees, mm.
    x_w : ndarray
        ``Xw`` of that point, mm.
    height_range_mm, x_range_mm : tuple
        The belt region the tables were built for; pixels whose ray leaves it
        (or misses the plane, or is not in front of the source) are NaN in
        every table.
    """

    position: np.ndarray
    path: np.ndarray
    height: np.ndarray
    x_w: np.ndarray
    height_range_mm: tuple[float, float]
    x_range_mm: tuple[float, float] | None

    @property
    def shape(self) -> tuple[int, int]:
        return self.position.shape

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of pixels with finite entries."""
        return np.isfinite(self.position)

    def lookup(self, cols, rows) -> dict[str, np.ndarray]:
        """Bilinear interpolation of all tables at sub-pixel CCD positions.

        Parameters
        ----------
        cols, rows : array_like, shape (N,)
            CCD pixel coordinates (col, row), e.g. sub-pixel laser-stripe
            centres; the centre of the top-left pixel is (0, 0).

        Returns
        -------
        dict of ndarray, shape (N,)
            ``position``, ``path``, ``height``, ``x_w`` (float64).  NaN outside
            the image or where a neighbour of non-zero weight is NaN.
        """
        c = as_float_array(cols, "cols", ndim=1, finite=False)
        r = as_float_array(rows, "rows", ndim=1, finite=False)
        if c.shape != r.shape:
            raise ValueError(f"cols and rows must have the same length, got {c.shape[0]} and {r.shape[0]}")
        out = K.bilinear_many(self._stack, c, r)
        return {"position": out[0], "path": out[1], "height": out[2], "x_w": out[3]}

    def __post_init__(self) -> None:
        object.__setattr__(self, "_stack", np.ascontiguousarray(
            np.stack([self.position, self.path, self.height, self.x_w]).astype(np.float32)))

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The four tables by name (for saving, e.g. with ``np.savez``)."""
        return {"position": self.position, "path": self.path, "height": self.height, "x_w": self.x_w}


def build_ccd_xray_luts(ccd: TsaiCamera, xray: LineScanCamera, image_shape=(480, 640),
                        height_range_mm=(0.0, 60.0), x_range_mm=None) -> CcdXrayLuts:
    """Build LUT_POSITION, LUT_PATH and the height LUT for every CCD pixel.

    Parameters
    ----------
    ccd : TsaiCamera
        Calibrated CCD camera viewing the laser plane Z_w = 0.
    xray : LineScanCamera
        Calibrated X-ray camera (beam plane = laser plane).
    image_shape : (int, int), default (480, 640)
        CCD image (rows, cols).
    height_range_mm : (float, float), default (0, 60)
        Heights ``-Yw`` of the belt region; outside it a pixel is NaN.
    x_range_mm : (float, float) or None
        ``Xw`` extent of the belt region (None: unlimited).

    Returns
    -------
    CcdXrayLuts
        float32 tables of ``image_shape``.

    Notes
    -----
    One compiled pass (numba) over the pixels, no temporaries: a 640 x 480
    camera takes a few ms.  :func:`build_ccd_xray_luts_numpy` is the same
    computation through the camera classes (the tests check they agree);
    ``benchmarks/bench_lut.py`` times both against a per-pixel Python loop.

    References
    ----------
    *Machine Vision Technology for Food Quality and Safety Inspections* (dissertation),
    sections 4.4 and 4.5.3, figure 4.9.
    """
    if not isinstance(ccd, TsaiCamera):
        raise TypeError(f"ccd must be a TsaiCamera, got {type(ccd).__name__}")
    if not isinstance(xray, LineScanCamera):
        raise TypeError(f"xray must be a LineScanCamera, got {type(xray).__name__}")
    try:
        h, w = (int(v) for v in image_shape)
    except (TypeError, ValueError):
        raise ValueError(f"image_shape must be (rows, cols), got {image_shape!r}") from None
    if h < 1 or w < 1:
        raise ValueError(f"image_shape must be positive (rows, cols), got {image_shape!r}")
    hr = as_float_array(height_range_mm, "height_range_mm", shape=(2,))
    if not hr[0] < hr[1]:
        raise ValueError(f"height_range_mm must be (low, high) with low < high, got {tuple(hr)}")
    xr = None
    if x_range_mm is not None:
        xr = as_float_array(x_range_mm, "x_range_mm", shape=(2,))
        if not xr[0] < xr[1]:
            raise ValueError(f"x_range_mm must be (low, high) with low < high, got {tuple(xr)}")
    tables = [np.empty((h, w), dtype=np.float32) for _ in range(4)]
    s = ccd.sensor
    K.ccd_xray_lut_kernel(h, w, np.array([ccd.f, ccd.kappa1, ccd.cx, ccd.cy, s.dpx, s.dpy, s.sx]),
                          np.ascontiguousarray(ccd.R), np.ascontiguousarray(ccd.T), xray.params,
                          float(hr[0]), float(hr[1]), -np.inf if xr is None else float(xr[0]),
                          np.inf if xr is None else float(xr[1]), *tables)
    return CcdXrayLuts(position=tables[0], path=tables[1], height=tables[2], x_w=tables[3],
                       height_range_mm=(float(hr[0]), float(hr[1])),
                       x_range_mm=None if xr is None else (float(xr[0]), float(xr[1])))


def build_ccd_xray_luts_numpy(ccd: TsaiCamera, xray: LineScanCamera, image_shape=(480, 640),
                              height_range_mm=(0.0, 60.0), x_range_mm=None) -> CcdXrayLuts:
    """Reference implementation of :func:`build_ccd_xray_luts` through the camera classes' vectorised
    methods (``unproject_to_plane``, ``project``, ``path_length``); same result, more memory.
    Used by the tests and the benchmark to check the numba kernel."""
    h, w = (int(v) for v in image_shape)
    hr = np.asarray(height_range_mm, dtype=float)
    xr = None if x_range_mm is None else np.asarray(x_range_mm, dtype=float)
    rows, cols = np.mgrid[0:h, 0:w]
    px = np.column_stack([cols.ravel().astype(np.float64), rows.ravel().astype(np.float64)])
    xy = ccd.unproject_to_plane(px)
    height = -xy[:, 1]
    ok = np.isfinite(xy).all(axis=1) & (height >= hr[0]) & (height <= hr[1])
    if xr is not None:
        ok &= (xy[:, 0] >= xr[0]) & (xy[:, 0] <= xr[1])
    xy_ok = np.where(ok[:, None], xy, 0.0)
    u = xray.project(xy_ok)
    D = xray.path_length(xy_ok)
    ok &= np.isfinite(u) & np.isfinite(D)

    def table(v: np.ndarray) -> np.ndarray:
        return np.where(ok, v, np.nan).astype(np.float32).reshape(h, w)

    return CcdXrayLuts(position=table(u), path=table(D), height=table(height), x_w=table(xy[:, 0]),
                       height_range_mm=(float(hr[0]), float(hr[1])),
                       x_range_mm=None if xr is None else (float(xr[0]), float(xr[1])))
