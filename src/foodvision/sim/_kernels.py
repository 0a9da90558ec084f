"""Numerical kernels of the rig twin (private; inputs are validated by the callers).

``render_block`` ray-casts one CCD frame of the calibration model: every
(super-sampled) pixel is back-projected through the TRUE Tsai model (pixel ->
distorted sensor mm -> undistorted, eq. 4.6 read forward, which needs no
inversion) and intersected with the belt plane and the model's box.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_BELT, _FRONT, _BACK, _TOP, _SIDE = 0, 1, 2, 3, 4


@numba.njit(cache=True, fastmath=True, inline='always')
def _face_albedo(X, Y, dots, gx0, gy0, gp, pins, smudges, alb_face, alb_dot, alb_pin):
    nr, nc = dots.shape[0], dots.shape[1]
    ci = int(math.floor((X - gx0) / gp + 0.5))
    rj = int(math.floor((gy0 - Y) / gp + 0.5))
    a = alb_face
    for dj in range(-1, 2):
        j = rj + dj
        if j < 0 or j >= nr:
            continue
        for di in range(-1, 2):
            i = ci + di
            if i < 0 or i >= nc:
                continue
            r = dots[j, i, 2]
            if r > 0.0:
                ex = X - dots[j, i, 0]
                ey = Y - dots[j, i, 1]
                if ex * ex + ey * ey < r * r:
                    a = alb_dot
    for p in range(pins.shape[0]):
        ex = X - pins[p, 0]
        ey = Y - pins[p, 1]
        if ex * ex + ey * ey < pins[p, 2] * pins[p, 2]:
            a = alb_pin
    for p in range(smudges.shape[0]):
        ex = X - smudges[p, 0]
        ey = Y - smudges[p, 1]
        if ex * ex + ey * ey < smudges[p, 2] * smudges[p, 2]:
            a = alb_dot
    return a


@numba.njit(cache=True, fastmath=True, inline='always')
def _shade(pu, pv, Rt, o, f, k1, dpx, dpy, sx, cx, cy, zshift, lo, hi, dots_front, dots_back, grid, pins,
           smudge_front, smudge_back, laser, alb, ambient, laser_peak):
    """Grey level and a surface/texture class of the ray through sub-pixel (pu, pv)."""
    xd = (pu - cx) * dpx / sx
    yd = (pv - cy) * dpy
    g = 1.0 + k1 * (xd * xd + yd * yd)
    xu = xd * g
    yu = yd * g
    d0 = Rt[0, 0] * xu + Rt[0, 1] * yu + Rt[0, 2] * f
    d1 = Rt[1, 0] * xu + Rt[1, 1] * yu + Rt[1, 2] * f
    d2 = Rt[2, 0] * xu + Rt[2, 1] * yu + Rt[2, 2] * f
    d = (d0, d1, d2)
    thit = 1e30
    surf = -1
    if d1 > 1e-12:
        t = -o[1] / d1
        if t > 0.0:
            thit = t
            surf = _BELT
    tmin = -1e30
    tmax = 1e30
    axis = -1
    ok = True
    for a in range(3):
        da = d[a]
        if abs(da) < 1e-12:
            if o[a] < lo[a] or o[a] > hi[a]:
                ok = False
        else:
            t1 = (lo[a] - o[a]) / da
            t2 = (hi[a] - o[a]) / da
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > tmin:
                tmin = t1
                axis = a
            if t2 < tmax:
                tmax = t2
    if ok and tmin <= tmax and tmin > 0.0 and tmin < thit:
        thit = tmin
        if axis == 2:
            surf = _FRONT if d2 > 0.0 else _BACK
        elif axis == 1:
            surf = _TOP if d1 > 0.0 else _SIDE
        else:
            surf = _SIDE
    if surf < 0:
        return 0.0, -1
    X = o[0] + thit * d0
    Y = o[1] + thit * d1
    Zw = o[2] + thit * d2 + zshift
    lit = 0.0
    cls = surf * 4
    if surf == _BELT:
        a_ = alb[5]
        lit = 1.0
    elif surf == _TOP:
        a_ = alb[3]
        lit = 1.0
    elif surf == _SIDE:
        a_ = alb[4]
    elif surf == _FRONT:
        a_ = _face_albedo(X, Y, dots_front, grid[0], grid[1], grid[2], pins, smudge_front, alb[0], alb[1], alb[2])
    else:
        a_ = _face_albedo(X, Y, dots_back, grid[0], grid[1], grid[2], pins, smudge_back, alb[0], alb[1], alb[2])
    if a_ == alb[1]:
        cls += 1
    elif a_ == alb[2] and surf >= _FRONT and surf <= _BACK:
        cls += 2
    val = a_ * ambient
    if lit > 0.0:
        dz = (Zw - (laser[0] + laser[1] * Y + laser[2] * X)) / laser[3]
        if dz * dz < 50.0:
            val += a_ * laser_peak * math.exp(-0.5 * dz * dz)
            if dz * dz < 16.0:
                cls += 3  # stripe: always super-sampled
    return val, cls


@numba.njit(cache=True, fastmath=True, parallel=True)
def render_block(H, W, ss, Rt, C, f, k1, dpx, dpy, sx, cx, cy, zshift, box, dots_front, dots_back, grid,
                 pins, smudge_front, smudge_back, laser, alb, ambient, laser_peak):
    """Ray-cast one frame of the calibration model; returns (H, W) float32 grey levels.

    Adaptive anti-aliasing: one ray through every pixel centre classifies the
    surface and texture it meets; pixels whose 3 x 3 neighbourhood meets more
    than one class (edges of dots, pins, faces) or the laser stripe are
    re-rendered with ``ss x ss`` rays, uniform pixels keep their one ray.

    Parameters (all float64 unless said): ``Rt`` = R^T (3, 3), ``C`` camera
    centre (world), Tsai intrinsics, ``zshift`` = tick * pitch (world Z of the
    scene origin), ``box`` = (x0, x1, y_top, z_front, z_back) in the scene
    frame, ``dots_*`` (n_rows, n_cols, 3) actual (X, Y, radius; 0 = missing),
    ``grid`` = (x0, y0, pitch) nominal, ``pins`` (P, 3) (X, Y, radius),
    ``smudge_*`` (S, 3), ``laser`` = (z0, tan tilt_x, tan tilt_y, sigma) world,
    ``alb`` = (face, dot, pin, top, side, belt).
    """
    out = np.zeros((H, W), dtype=np.float32)
    cls = np.empty((H, W), dtype=np.int32)
    inv = 1.0 / ss
    lo = np.array([box[0], box[2], box[3]])
    hi = np.array([box[1], 0.0, box[4]])
    o = np.array([C[0], C[1], C[2] - zshift])
    lz = np.array([laser[0], laser[1], laser[2], laser[3]])
    for v in numba.prange(H):
        for u in range(W):
            val, c = _shade(float(u), float(v), Rt, o, f, k1, dpx, dpy, sx, cx, cy, zshift, lo, hi, dots_front,
                            dots_back, grid, pins, smudge_front, smudge_back, lz, alb, ambient, laser_peak)
            out[v, u] = val
            cls[v, u] = c
    for v in numba.prange(H):
        for u in range(W):
            c0 = cls[v, u]
            mixed = (c0 % 4) == 3
            if not mixed:
                for dv in range(-1, 2):
                    vv = v + dv
                    if vv < 0 or vv >= H:
                        continue
                    for du in range(-1, 2):
                        uu = u + du
                        if uu >= 0 and uu < W and cls[vv, uu] != c0:
                            mixed = True
            if not mixed:
                continue
            acc = 0.0
            for sv in range(ss):
                for su in range(ss):
                    pu = u - 0.5 + (su + 0.5) * inv
                    pv = v - 0.5 + (sv + 0.5) * inv
                    val, c = _shade(pu, pv, Rt, o, f, k1, dpx, dpy, sx, cx, cy, zshift, lo, hi, dots_front,
                                    dots_back, grid, pins, smudge_front, smudge_back, lz, alb, ambient, laser_peak)
                    acc += val
            out[v, u] = acc * inv * inv
    return out


def rect_chords(src: np.ndarray, dirs: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    """Length (mm) of each ray ``src + t dirs`` (t > 0, unit ``dirs`` (N, 2)) inside [x0, x1] x [y0, y1]."""
    tmin = np.zeros(len(dirs))
    tmax = np.full(len(dirs), np.inf)
    for a, (lo, hi) in enumerate(((x0, x1), (y0, y1))):
        da = dirs[:, a]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - src[a]) / da
            t2 = (hi - src[a]) / da
        par = np.abs(da) < 1e-15
        inside = (src[a] >= lo) & (src[a] <= hi)
        t1 = np.where(par, np.where(inside, -np.inf, np.inf), t1)
        t2 = np.where(par, np.where(inside, np.inf, -np.inf), t2)
        tmin = np.maximum(tmin, np.minimum(t1, t2))
        tmax = np.minimum(tmax, np.maximum(t1, t2))
    return np.clip(tmax - tmin, 0.0, None)


def circle_chords(src: np.ndarray, dirs: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Total length (mm) of each ray (N,) inside a set of discs ``centres`` (P, 2), ``radii`` (P,)."""
    rel = centres[None, :, :] - src[None, None, :]  # (1, P, 2)
    along = rel[..., 0] * dirs[:, None, 0] + rel[..., 1] * dirs[:, None, 1]  # (N, P)
    perp2 = (rel[..., 0] ** 2 + rel[..., 1] ** 2) - along ** 2
    h2 = radii[None, :] ** 2 - perp2
    chord = np.where((h2 > 0) & (along > 0), 2.0 * np.sqrt(np.clip(h2, 0.0, None)), 0.0)
    return chord.sum(axis=1)
