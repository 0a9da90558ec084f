"""Predicted uncertainty of the calibrated CCD-to-X-ray mapping (mrcal-style, first order).

The mapping of a CCD pixel to the X-ray detector, ``u'(p) = xray(ccd^-1(p))``
(LUT_POSITION), depends on the 10 Tsai parameters of the CCD and the 5 of the
X-ray camera.  With their covariances ``C_ccd`` and ``C_xray`` from the final
solves (residual-variance scaled), the first-order variance of ``u'`` at pixel
``p`` is ``J_c C_ccd J_c^T + J_x C_xray J_x^T`` (central differences for the
Jacobians).  The two calibrations use disjoint data (dots vs pin shadows), so
their estimates are independent.

References
----------
mrcal, "Projection uncertainty", https://mrcal.secretsauce.net/uncertainty.html;
Hartley and Zisserman 2004, section 5.2 (first-order propagation).
"""

from __future__ import annotations

import numpy as np

from foodvision.camera import LineScanCamera, TsaiCamera

__all__ = ["mapping_uncertainty"]


def _u(cam: TsaiCamera, xray: LineScanCamera, px: np.ndarray) -> np.ndarray:
    return xray.project(cam.unproject_to_plane(px))


def mapping_uncertainty(ccd_cal, xray_cal, x_range=(-145.0, 145.0), height_range: float = 55.0,
                        image_shape=(480, 640), step: int = 32) -> dict:
    """First-order standard deviation of the CCD-to-X-ray mapping over the belt region.

    Parameters
    ----------
    ccd_cal : TsaiCalibration
        The CCD's calibration (camera and 10 x 10 covariance).
    xray_cal : LineScanCalibration
        The X-ray camera's calibration (camera and 5 x 5 covariance).
    x_range : (float, float)
        Belt region across, mm.
    height_range : float
        Region height above the belt, mm.
    image_shape : (int, int)
        CCD (rows, cols).
    step : int
        Pixel grid spacing.

    Returns
    -------
    dict
        ``rms_mm`` (RMS over the region of the per-pixel standard deviation,
        times the detector pitch), ``max_mm``, ``ccd_part_mm``, ``xray_part_mm``
        (RMS of each contribution) and ``n_pixels``.
    """
    cam, xr = ccd_cal.camera, xray_cal.camera
    h, w = image_shape
    cols, rows = np.meshgrid(np.arange(0, w, step, dtype=float), np.arange(0, h, step, dtype=float))
    px = np.column_stack([cols.ravel(), rows.ravel()])
    xy = cam.unproject_to_plane(px)
    ok = np.isfinite(xy).all(axis=1) & (xy[:, 0] >= x_range[0]) & (xy[:, 0] <= x_range[1]) & \
        (xy[:, 1] <= 0) & (xy[:, 1] >= -height_range)
    px = px[ok]
    if len(px) == 0:
        raise ValueError("no CCD pixel of the grid sees the belt region; check x_range and height_range")
    Jc = _central_jacobian(lambda q: _u(TsaiCamera.from_params(cam.sensor, q), xr, px), cam.params)
    Jx = _central_jacobian(lambda q: _u(cam, LineScanCamera.from_params(q, xr.pixel_mm), px), xr.params)
    vc = np.einsum("ni,ij,nj->n", Jc, ccd_cal.covariance, Jc)
    vx = np.einsum("ni,ij,nj->n", Jx, xray_cal.covariance, Jx)
    s = np.sqrt(np.clip(vc + vx, 0, None)) * xr.pixel_mm
    return {"rms_mm": float(np.sqrt(np.mean(s ** 2))), "max_mm": float(s.max()),
            "ccd_part_mm": float(np.sqrt(np.mean(vc)) * xr.pixel_mm),
            "xray_part_mm": float(np.sqrt(np.mean(vx)) * xr.pixel_mm), "n_pixels": int(len(px))}


def _central_jacobian(fun, p0: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian (N, P) of ``fun`` (P,) -> (N,) at ``p0``, relative steps 1e-6."""
    p0 = np.asarray(p0, dtype=np.float64)
    cols = []
    for i in range(p0.size):
        d = 1e-6 * max(1.0, abs(p0[i]))
        pp, pm = p0.copy(), p0.copy()
        pp[i] += d
        pm[i] -= d
        cols.append((fun(pp) - fun(pm)) / (2 * d))
    return np.column_stack(cols)
