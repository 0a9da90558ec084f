"""Laser sheet versus X-ray fan beam: estimate the misalignment and correct range points (chapter 7).

The whole method of chapter 4 assumes the laser sheet lies in the X-ray beam
plane Z_w = 0.  We estimate the sheet as the plane
``Z_w = offset + tan(tilt_y) X_w + tan(tilt_x) Y_w`` from the calibration
pass itself:

* the world frame is the X-ray's: a CCD calibrated on a face in its selected
  frame knows its full pose relative to that face, and the X-ray image says
  where that face was (its sub-tick crossing), so the CCD pose is moved by
  ``(tick - face_tick) * pitch`` along Z_w into the beam's frame;
* in frames where the laser meets a surface of known height -- the bare belt
  (Y_w = 0) before/after the model, and the model's top (Y_w = -height) while
  it spans the beams -- each stripe pixel's ray, intersected with that
  surface, gives a 3-D point of the sheet;
* a least-squares plane through these points (all four cameras) gives offset
  and tilts with standard errors.

:func:`laser_points` then corrects range measurements: a stripe pixel is
intersected with the estimated sheet (not Z_w = 0), and its Z_w says how many
ticks later (``-Z_w / pitch``) the X-ray line sees that point.

:func:`sheet_camera` builds the same correction into the look-up tables: the
sheet point ``(X, Y, z0 + a X + b Y)`` is ``M (X, Y, 0) + z0 e_z`` with the
shear ``M = I + e_z (a, b, 0)``, so a camera whose rotation has the columns
``r1 + a r3``, ``r2 + b r3`` (re-orthonormalised; the error is of order
``tan(tilt)^2``, micrometres) and whose translation is ``T + z0 r3`` maps each
pixel, through the ordinary plane back-projection ``Z_w = 0``, to the
``(X_w, Y_w)`` of the sheet point the pixel sees.  ``(X_w, Y_w)`` is all the
fan beam needs (the belt moves along Z_w), so LUT_POSITION, LUT_PATH and the
height LUT of that camera are the corrected tables; the remaining
registration delay ``-Z_w / pitch`` ticks is affine in ``(X_w, Y_w)``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import uniform_filter1d

from foodvision._validation import as_float_array, check_image_uint8
from foodvision.camera import TsaiCamera

__all__ = ["stripe_peaks", "pixel_rays", "estimate_coplanarity", "laser_points", "sheet_camera", "shift_camera_z"]


def stripe_peaks(image, *, expected_rows=None, window: int = 12, min_contrast: float = 10.0,
                 half: int = 3) -> np.ndarray:
    """Sub-pixel laser-stripe row per column (the brightest thin ridge), (N, 2) (col, row).

    A column's ridge response is ``I(r) - (I(r - 5) + I(r + 5)) / 2``; its
    maximum above ``min_contrast`` grey levels is refined by the centroid of
    the response over ``+-half`` rows.

    Parameters
    ----------
    image : ndarray (H, W) uint8
    expected_rows : ndarray (W,), optional
        Predicted stripe row per column (NaN: skip the column); the search is
        limited to ``+-window`` rows around it, so that other bright ridges
        (the face between two rows of dots) are not taken for the stripe.
    """
    img = check_image_uint8(image, "image").astype(np.float32)
    Himg, W = img.shape
    img = uniform_filter1d(img, 3, axis=1)
    resp = np.zeros_like(img)
    resp[5:-5] = img[5:-5] - 0.5 * (img[:-10] + img[10:])
    if expected_rows is not None:
        e = np.asarray(expected_rows, dtype=np.float64)
        rows = np.arange(Himg)[:, None]
        allowed = np.abs(rows - e[None, :]) <= window
        allowed &= np.isfinite(e)[None, :]
        resp = np.where(allowed, resp, -np.inf)
    r = np.argmax(resp, axis=0)
    peak = resp[r, np.arange(W)]
    cols = np.flatnonzero((peak > min_contrast) & (r > half + 5) & (r < Himg - half - 6))
    out = []
    for c in cols:
        rr = np.arange(r[c] - half, r[c] + half + 1)
        w = np.clip(resp[rr, c], 0.0, None)
        if np.isfinite(w).all() and w.sum() > 0:
            out.append((c, float((w * rr).sum() / w.sum())))
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def _expected_rows(cam: TsaiCamera, y0: float, x_min: float, x_max: float, width: int) -> np.ndarray:
    X = np.linspace(x_min, x_max, 400)
    px = cam.project(np.column_stack([X, np.full_like(X, y0), np.zeros_like(X)]))
    ok = np.isfinite(px).all(axis=1)
    px = px[ok]
    if len(px) < 2:
        return np.full(width, np.nan)
    o = np.argsort(px[:, 0])
    cols = np.arange(width, dtype=float)
    e = np.interp(cols, px[o, 0], px[o, 1], left=np.nan, right=np.nan)
    return e


def pixel_rays(cam: TsaiCamera, pixels) -> tuple[np.ndarray, np.ndarray]:
    """World origin (3,) and unit directions (N, 3) of the rays of (distorted) pixels."""
    px = as_float_array(pixels, "pixels", shape=(None, 2))
    s = cam.sensor
    xd = s.dpx * (px[:, 0] - cam.cx) / s.sx
    yd = s.dpy * (px[:, 1] - cam.cy)
    xu = cam.undistort(np.column_stack([xd, yd]))
    d = np.column_stack([xu, np.full(len(xu), cam.f)]) @ cam.R  # R^T d
    return cam.center_world, d / np.linalg.norm(d, axis=1, keepdims=True)


def _hit_y(cam: TsaiCamera, pixels: np.ndarray, y0: float, z_shift: float) -> np.ndarray:
    C, d = pixel_rays(cam, pixels)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (y0 - C[1]) / d[:, 1]
    P = C[None, :] + t[:, None] * d
    P[:, 2] += z_shift
    P[~(t > 0)] = np.nan
    return P


def estimate_coplanarity(source, cal, *, n_frames: int = 4) -> dict:
    """Estimate the laser sheet's offset and tilts relative to the beam plane from the calibration pass.

    Parameters
    ----------
    source : Source
        The calibration pass.
    cal : RigCalibration
        Its calibration (faces, frames, CCD cameras).
    n_frames : int
        Frames per camera and surface used.

    Returns
    -------
    dict
        ``offset_mm``, ``tilt_x`` and ``tilt_y`` (rad), their standard errors
        ``*_std``, ``rms_mm`` of the plane fit, ``n_points``, and per camera the
        number of stripe points used.
    """
    model = source.calibration_model
    H = float(model["height"])
    x_min, x_max = float(model["x_min"]), float(model["x_max"])
    pitch = float(source.rig["pitch_mm"])
    kb, kf = cal.faces.back, cal.faces.front
    ticks = source.ticks
    pts, per_cam, labels = [], {}, []
    for name, r in cal.ccd.items():
        cam = r.calibration.camera
        face_tick = kf if source.rig["ccds"][name]["face"] == "front" else kb
        z_shift = (r.tick - face_tick) * pitch  # calibration plane -> beam frame
        upstream = source.rig["ccds"][name]["face"] == "front"
        # bare belt: after the model has passed (upstream cameras) / before it arrives (downstream)
        if upstream:
            belt_ticks = [t for t in ticks if t > kf + 3][-n_frames:]
        else:
            belt_ticks = [t for t in ticks if t < kb - 3][:n_frames]
        mid = int(round((kb + kf) / 2))
        top_ticks = [t for t in range(mid - n_frames // 2, mid - n_frames // 2 + n_frames) if kb + 3 < t < kf - 3]
        n_cam = 0
        for y0, tks in ((0.0, belt_ticks), (-H, top_ticks)):
            for t in tks:
                try:
                    fr = source.ccd_frame(name, t)
                except LookupError:
                    continue
                pk = stripe_peaks(fr, expected_rows=_expected_rows(cam, y0, x_min, x_max, fr.shape[1]))
                if len(pk) < 20:
                    continue
                P = _hit_y(cam, pk, y0, z_shift)
                ok = np.isfinite(P).all(axis=1) & (P[:, 0] > x_min + 3) & (P[:, 0] < x_max - 3)
                ok &= np.abs(P[:, 2]) < 20.0
                P = P[ok]
                if len(P) > 10:
                    med = np.median(P[:, 2])
                    P = P[np.abs(P[:, 2] - med) < 2.0]
                pts.append(P)
                labels.append(np.full(len(P), len(per_cam)))
                n_cam += len(P)
        per_cam[name] = n_cam
    if not pts:
        raise RuntimeError("no laser stripe found on the belt or on the model's top")
    P = np.concatenate(pts)
    lab = np.concatenate(labels)
    if len(P) < 50 or np.ptp(P[:, 1]) < 1.0:
        raise RuntimeError(f"too few laser points ({len(P)}) or only one height; cannot fit the sheet")
    coef, keep, res, cov = _fit_plane(P)
    P, lab = P[keep], lab[keep]
    std_formal = np.sqrt(np.diag(cov))
    # the points of one camera share its calibration error: the honest uncertainty is the spread of
    # leave-one-camera-out fits (jackknife over cameras)
    cams = np.unique(lab)
    jk = []
    for c in cams:
        sub = P[lab != c]
        if len(sub) > 50 and np.ptp(sub[:, 1]) > 1.0:
            jk.append(_fit_plane(sub)[0])
    if len(jk) >= 2:
        jk = np.asarray(jk)
        n = len(jk)
        std = np.sqrt((n - 1) / n * np.sum((jk - jk.mean(axis=0)) ** 2, axis=0))
        std = np.maximum(std, std_formal)
    else:
        std = std_formal

    def ang_std(v, k):
        return float(v / (1 + coef[k] ** 2))

    return {"offset_mm": float(coef[0]), "tilt_y": float(math.atan(coef[1])), "tilt_x": float(math.atan(coef[2])),
            "offset_mm_std": float(std[0]), "tilt_y_std": ang_std(std[1], 1), "tilt_x_std": ang_std(std[2], 2),
            "offset_mm_std_formal": float(std_formal[0]), "rms_mm": float(np.sqrt(np.mean(res ** 2))),
            "n_points": int(len(P)), "points_per_camera": per_cam,
            "model": "Z_w = offset_mm + tan(tilt_y) X_w + tan(tilt_x) Y_w",
            "uncertainty": "jackknife over cameras (leave one camera out), at least the formal LSQ value"}


def _fit_plane(P: np.ndarray):
    """Robust LSQ plane Z = c0 + c1 X + c2 Y: fit, drop > 4 robust sigmas, refit (x3)."""
    keep = np.ones(len(P), dtype=bool)
    for _ in range(3):
        A = np.column_stack([np.ones(keep.sum()), P[keep, 0], P[keep, 1]])
        coef, *_ = np.linalg.lstsq(A, P[keep, 2], rcond=None)
        res_all = P[:, 2] - np.column_stack([np.ones(len(P)), P[:, 0], P[:, 1]]) @ coef
        s = 1.4826 * np.median(np.abs(res_all[keep]))
        keep = np.abs(res_all) < max(4 * s, 1e-3)
    A = np.column_stack([np.ones(keep.sum()), P[keep, 0], P[keep, 1]])
    coef, *_ = np.linalg.lstsq(A, P[keep, 2], rcond=None)
    res = P[keep, 2] - A @ coef
    sigma2 = float(res @ res / max(len(res) - 3, 1))
    cov = sigma2 * np.linalg.inv(A.T @ A)
    return coef, keep, res, cov


def laser_points(cam: TsaiCamera, pixels, plane: dict | None, pitch: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """Range points of stripe pixels on the (possibly misaligned) laser sheet.

    Parameters
    ----------
    cam : TsaiCamera
        Calibrated CCD (world = beam frame).
    pixels : array_like, shape (N, 2)
        Sub-pixel stripe positions (col, row).
    plane : dict or None
        ``offset_mm``, ``tilt_x``, ``tilt_y`` from :func:`estimate_coplanarity`;
        None means the sheet is the beam plane Z_w = 0 (the text's assumption).
    pitch : float
        Encoder pitch, mm.

    Returns
    -------
    points : ndarray, shape (N, 3)
        (X_w, Y_w, Z_w) on the sheet, mm (NaN where the ray misses it).
    tick_offset : ndarray, shape (N,)
        ``-Z_w / pitch``: the X-ray line that sees the point comes this many ticks later.
    """
    C, d = pixel_rays(cam, pixels)
    if plane is None:
        z0, a, b = 0.0, 0.0, 0.0
    else:
        z0, a, b = float(plane["offset_mm"]), math.tan(plane["tilt_y"]), math.tan(plane["tilt_x"])
    # (C + t d)_z = z0 + a (C + t d)_x + b (C + t d)_y
    num = z0 + a * C[0] + b * C[1] - C[2]
    den = d[:, 2] - a * d[:, 0] - b * d[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    P = C[None, :] + t[:, None] * d
    P[~(t > 0)] = np.nan
    return P, -P[:, 2] / pitch


def shift_camera_z(cam: TsaiCamera, dz_mm: float) -> TsaiCamera:
    """The same camera in a world frame shifted along Z_w: world ``Z_new = Z_old + dz_mm``.

    A CCD calibrated on a face that stood ``dz_mm`` from the beam plane in its
    calibration frame (the face's sub-tick crossing from the X-ray image) is
    moved into the beam frame by ``shift_camera_z(cam, dz_mm)``.

    Parameters
    ----------
    cam : TsaiCamera
    dz_mm : float
        Shift, mm.

    Returns
    -------
    TsaiCamera
        ``R`` unchanged, ``T - dz_mm * r3`` (``r3`` the third column of ``R``).
    """
    dz = float(dz_mm)
    if not math.isfinite(dz):
        raise ValueError(f"dz_mm must be finite, got {dz_mm!r}")
    return TsaiCamera(cam.sensor, cam.f, cam.kappa1, cam.R, cam.T - dz * cam.R[:, 2], cam.cx, cam.cy)


def sheet_camera(cam: TsaiCamera, plane: dict | None) -> TsaiCamera:
    """An equivalent camera whose plane ``Z_w = 0`` is the (misaligned) laser sheet seen along Z_w.

    ``sheet_camera(cam, plane).unproject_to_plane(px)`` equals the ``(X_w,
    Y_w)`` of ``laser_points(cam, px, plane)`` to order ``tan(tilt)^2``
    (below 1 um for mrad tilts over the belt), so the LUTs built from it
    (:func:`foodvision.camera.build_ccd_xray_luts`) are corrected for the
    misalignment (module docstring).

    Parameters
    ----------
    cam : TsaiCamera
        Calibrated CCD (world = beam frame).
    plane : dict or None
        ``offset_mm``, ``tilt_x``, ``tilt_y`` (rad) of :func:`estimate_coplanarity`;
        None returns ``cam`` (sheet = beam plane).

    Returns
    -------
    TsaiCamera
    """
    if plane is None:
        return cam
    try:
        z0, a, b = float(plane["offset_mm"]), math.tan(plane["tilt_y"]), math.tan(plane["tilt_x"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"plane must have 'offset_mm', 'tilt_x' and 'tilt_y', got {plane!r}") from exc
    if not all(math.isfinite(v) for v in (z0, a, b)):
        raise ValueError(f"plane parameters must be finite, got {plane!r}")
    R = np.asarray(cam.R, dtype=np.float64)
    c1 = R[:, 0] + a * R[:, 2]
    c2 = R[:, 1] + b * R[:, 2]
    c1 = c1 / np.linalg.norm(c1)
    c2 = c2 - (c2 @ c1) * c1
    c2 = c2 / np.linalg.norm(c2)
    R2 = np.column_stack([c1, c2, np.cross(c1, c2)])
    return TsaiCamera(cam.sensor, cam.f, cam.kappa1, R2, cam.T + z0 * R[:, 2], cam.cx, cam.cy)
