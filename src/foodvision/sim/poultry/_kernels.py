"""Numba kernels of the poultry twin: height-field sampling, ray paths, stripe rows, column rendering.

Private: :mod:`foodvision.sim.poultry` validates inputs and calls these with
contiguous float64 arrays.  A fillet's height field is passed as ``grid``
(nv, nu) mm with its pose vector ``p`` (``Fillet.params()``: xc, zc, cos, sin,
u0, v0, spacing; scene mm).  All kernels are compiled with ``cache=True`` and
release the GIL (``nogil``) so the X-ray line and the cameras of a block can
be rendered on two threads.
"""

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def height_at(grid, p, x, z):
    """Height (mm) of the field at scene (x, z): bilinear on the grid, 0 off it."""
    du = x - p[0]
    dz = z - p[1]
    u = p[2] * du + p[3] * dz
    v = -p[3] * du + p[2] * dz
    fj = (u - p[4]) / p[6]
    fi = (v - p[5]) / p[6]
    nv, nu = grid.shape
    if fi < 0.0 or fj < 0.0 or fi > nv - 1.0 or fj > nu - 1.0:
        return 0.0
    i = int(fi)
    j = int(fj)
    if i >= nv - 1:
        i = nv - 2
    if j >= nu - 1:
        j = nu - 2
    a = fi - i
    b = fj - j
    return ((1 - a) * ((1 - b) * grid[i, j] + b * grid[i, j + 1])
            + a * ((1 - b) * grid[i + 1, j] + b * grid[i + 1, j + 1]))


@numba.njit(cache=True, nogil=True)
def heights(grid, p, xs, zs):
    """:func:`height_at` at every point (xs[n], zs[n]); (N,) mm."""
    out = np.empty(xs.shape[0])
    for n in range(xs.shape[0]):
        out[n] = height_at(grid, p, xs[n], zs[n])
    return out


@numba.njit(cache=True, nogil=True)
def meat_paths(grid, p, zs, hmax_t, xlo_t, xhi_t, sx, sy, dirs):
    """Meat path length (mm) along each ray (source + lam dir) in each slice z.

    The ray is marched upward from the belt to the
    slice's maximum height ``hmax_t`` in 1 mm height steps; a crossing of the surface is located by
    linear interpolation of ``h(X) - height`` (exact for a locally planar
    surface); re-entries are counted.  Rays whose footprint misses the slice's
    extent ``[xlo_t, xhi_t]`` are skipped.
    """
    nt = zs.shape[0]
    npx = dirs.shape[0]
    out = np.zeros((nt, npx))
    dy_step = 1.0
    for t in range(nt):
        hm = hmax_t[t]
        if hm <= 0.0:
            continue
        nstep = int(hm / dy_step) + 2
        z = zs[t]
        for j in range(npx):
            dx = dirs[j, 0]
            dyy = dirs[j, 1]
            lam0 = (0.0 - sy) / dyy
            lam1 = (-hm - sy) / dyy
            x0 = sx + lam0 * dx
            x1 = sx + lam1 * dx
            if max(x0, x1) < xlo_t[t] or min(x0, x1) > xhi_t[t]:
                continue
            dl = dy_step / dyy
            acc = 0.0
            g_prev = height_at(grid, p, x0, z)
            for k in range(1, nstep):
                lam = (-k * dy_step - sy) / dyy
                g = height_at(grid, p, sx + lam * dx, z) - k * dy_step
                if g_prev > 0.0 and g > 0.0:
                    acc += dl
                elif g_prev > 0.0 and g <= 0.0:
                    acc += dl * g_prev / (g_prev - g)
                elif g_prev <= 0.0 and g > 0.0:
                    acc += dl * g / (g - g_prev)
                g_prev = g
            out[t, j] = acc
    return out


@numba.njit(cache=True, nogil=True)
def ellipsoid_chords(M, c, zs, sx, sy, dirs):
    """Chord length (mm) of each ray (in slice z) through the ellipsoid (M, c)."""
    nt = zs.shape[0]
    npx = dirs.shape[0]
    out = np.zeros((nt, npx))
    for t in range(nt):
        q0 = sx - c[0]
        q1 = sy - c[1]
        q2 = zs[t] - c[2]
        Cq = (q0 * (M[0, 0] * q0 + M[0, 1] * q1 + M[0, 2] * q2) + q1 * (M[1, 0] * q0 + M[1, 1] * q1 + M[1, 2] * q2)
              + q2 * (M[2, 0] * q0 + M[2, 1] * q1 + M[2, 2] * q2)) - 1.0
        for j in range(npx):
            d0 = dirs[j, 0]
            d1 = dirs[j, 1]
            A = d0 * (M[0, 0] * d0 + M[0, 1] * d1) + d1 * (M[1, 0] * d0 + M[1, 1] * d1)
            B = d0 * (M[0, 0] * q0 + M[0, 1] * q1 + M[0, 2] * q2) + d1 * (M[1, 0] * q0 + M[1, 1] * q1 + M[1, 2] * q2)
            disc = B * B - A * Cq
            if disc > 0.0:
                out[t, j] = 2.0 * math.sqrt(disc) / A
    return out


@numba.njit(cache=True, nogil=True)
def rows_at_columns(cols, rows, vis, ncol, out):
    """Per tick, stripe row at each integer column by linear interpolation along visible samples.

    ``out`` (nt, ncol) is filled where a visible segment covers the column;
    where two segments cover a column the lower (larger-row) one wins.  Columns
    spanned by the samples but not covered are set NaN (occluded), others are left.
    """
    nt, ns = cols.shape
    for t in range(nt):
        cmin = 1e18
        cmax = -1e18
        for i in range(ns):
            c = cols[t, i]
            if c == c:
                cmin = min(cmin, c)
                cmax = max(cmax, c)
        if cmax < cmin:
            continue
        a = max(0, int(math.ceil(cmin)))
        b = min(ncol - 1, int(math.floor(cmax)))
        for cc in range(a, b + 1):
            out[t, cc] = np.nan
        for i in range(ns - 1):
            if not (vis[t, i] and vis[t, i + 1]):
                continue
            c0 = cols[t, i]
            c1 = cols[t, i + 1]
            r0 = rows[t, i]
            r1 = rows[t, i + 1]
            if not (c0 == c0 and c1 == c1 and r0 == r0 and r1 == r1):
                continue
            if abs(c1 - c0) > 6.0:
                continue
            lo = min(c0, c1)
            hi = max(c0, c1)
            ka = max(0, int(math.ceil(lo)))
            kb = min(ncol - 1, int(math.floor(hi)))
            for cc in range(ka, kb + 1):
                w = (cc - c0) / (c1 - c0) if c1 != c0 else 0.0
                r = r0 + w * (r1 - r0)
                cur = out[t, cc]
                if cur != cur or r > cur:
                    out[t, cc] = r
    return out


@numba.njit(cache=True, inline="always")
def _xorshift(state):
    """Advance the 64-bit xorshift generator held in ``state[0]``; return its new value."""
    x = state[0]
    x ^= (x << np.uint64(13)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    x ^= x >> np.uint64(7)
    x ^= (x << np.uint64(17)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    state[0] = x
    return x


@numba.njit(cache=True, nogil=True)
def render_columns(rows_true, amp, sigma, looks, noise, bg, half, nrow, want_windows, thresh_frac, seed, table,
                    table2, prof_row, prof_amp, win, win_row0):
    """Render each column's stripe window and (smart camera) its centre-of-gravity row.

    rows_true, amp, sigma: (nt, ncol). Outputs prof_row (float32, NaN none), prof_amp (uint8),
    and if want_windows: win (nt, ncol, 2*half+1) uint8 and win_row0 (nt, ncol) int32.
    Speckle: ``table2`` holds log-normal intensity factors with the mean (1)
    and variance (1/looks) of fully developed speckle averaged over ``looks``
    looks; ``table`` standard normal deviates (read noise).
    """
    nt, ncol = rows_true.shape
    W = 2 * half + 1
    vals = np.empty(W)
    state = np.empty(1, dtype=np.uint64)
    for t in range(nt):
        state[0] = (np.uint64(seed) * np.uint64(2654435761) + np.uint64(t) * np.uint64(40503)
                    + np.uint64(88172645463325252))
        for _ in range(4):
            _xorshift(state)
        for c in range(ncol):
            r = rows_true[t, c]
            if r != r or amp[t, c] <= 0.0:
                prof_row[t, c] = np.nan
                prof_amp[t, c] = 0
                if want_windows:
                    win_row0[t, c] = -1
                continue
            r0 = int(math.floor(r + 0.5)) - half
            s2 = 2.0 * sigma[t, c] * sigma[t, c]
            vmax = 0.0
            # Gaussian profile by recurrence: g(k+1) = g(k) q(k), q(k+1) = q(k) exp(-2 / s2)
            e0 = r0 - r
            g = math.exp(-e0 * e0 / s2)
            q = math.exp(-(2.0 * e0 + 1.0) / s2)
            qq = math.exp(-2.0 / s2)
            for k in range(W):
                rr = r0 + k
                d2 = (rr - r) ** 2
                gk = g
                g *= q
                q *= qq
                if rr < 0 or rr >= nrow:
                    vals[k] = 0.0
                    continue
                if d2 >= 4.5 * s2 and not want_windows:
                    # outside the stripe's support the pixel is background: far below the
                    # centre-of-gravity threshold, so it does not enter the estimate
                    vals[k] = bg
                    continue
                x = _xorshift(state)
                v = bg + noise * table[int(x & np.uint64(0xFFF))]
                if d2 < 4.5 * s2:
                    v += amp[t, c] * gk * table2[int((x >> np.uint64(20)) & np.uint64(0xFFF))]
                v = min(255.0, max(0.0, math.floor(v + 0.5)))
                vals[k] = v
                if v > vmax:
                    vmax = v
            if want_windows:
                win_row0[t, c] = r0
                for k in range(W):
                    win[t, c, k] = np.uint8(vals[k])
            # on-sensor estimator: centre of gravity above a threshold
            th = bg + thresh_frac * (vmax - bg)
            sw = 0.0
            swr = 0.0
            for k in range(W):
                e = vals[k] - th
                if e > 0.0:
                    sw += e
                    swr += e * (r0 + k)
            if sw > 0.0 and vmax - bg > 4.0 * noise + 4.0:
                prof_row[t, c] = swr / sw
                prof_amp[t, c] = np.uint8(vmax)
            else:
                prof_row[t, c] = np.nan
                prof_amp[t, c] = 0


@numba.njit(cache=True, nogil=True)
def visible_along_sight(grid, p, hmax, px, py, pz, cx, cy, cz, step, out):
    """``out[i]``: the segment from surface point i (px, py, pz) towards the camera clears the surface.

    The camera is at (cx, cy) and ``cz[i]`` along the belt relative to the point; the sight line is
    marched in horizontal steps of ``step`` mm up to the height ``hmax`` (mm) above which nothing
    can occlude; a point is hidden where the field rises more than 0.05 mm above the line.
    """
    n = px.shape[0]
    for i in range(n):
        out[i] = True
        hx = cx - px[i]
        hy = cy - py[i]
        hz = cz[i]  # camera z relative to the point, along the belt
        if hy >= 0.0:
            continue
        horiz = math.sqrt(hx * hx + hz * hz)
        h0 = -py[i]
        tmax = (hmax - h0) / (-hy)
        if tmax <= 0.0:
            continue
        dt = step / max(horiz, 1e-9)
        t = dt
        while t < tmax:
            x = px[i] + t * hx
            z = pz[i] + t * hz
            hr = h0 + t * (-hy)
            if height_at(grid, p, x, z) > hr + 0.05:
                out[i] = False
                break
            t += dt

