"""Numerical kernels of the inspection pipeline (private; numba, ``cache=True``, ``nogil=True``: they run
while other threads hold the interpreter lock, e.g. the inspector's worker threads).

Nothing here validates its input: the public functions in :mod:`foodvision.xray`
do.  Arrays are C-contiguous float64 unless stated.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# ----------------------------------------------------------------------------- stripe peaks


@numba.njit(cache=True, inline="always")
def _subpixel(vm, v0, vp, method):
    """Offset (-0.5..0.5) of the peak from the centre sample of three (method 0 Gaussian, 1 parabola)."""
    if method == 0 and vm > 0.0 and v0 > 0.0 and vp > 0.0:
        lm = math.log(vm)
        l0 = math.log(v0)
        lp = math.log(vp)
        den = lm - 2.0 * l0 + lp
        if den < 0.0:
            d = 0.5 * (lm - lp) / den
            if -0.5 <= d <= 0.5:
                return d
    den = vm - 2.0 * v0 + vp
    if den < 0.0:
        d = 0.5 * (vm - vp) / den
        if d < -0.5:
            d = -0.5
        elif d > 0.5:
            d = 0.5
        return d
    return 0.0


@numba.njit(cache=True, nogil=True)
def peaks_in_windows(win, row0, method, min_peak, background, thresh_frac, out_row, out_amp):
    """Sub-pixel stripe row per column from column windows.

    win (nt, ncol, W) uint8, row0 (nt, ncol) int (first row of each window,
    < 0: no window).  method 0 Gaussian 3-point, 1 parabola 3-point, 2 centre
    of gravity above ``background + thresh_frac (peak - background)``.
    Columns whose peak is below ``min_peak`` grey levels above background: NaN.
    """
    nt, ncol, W = win.shape
    for t in range(nt):
        for c in range(ncol):
            if row0[t, c] < 0:
                out_row[t, c] = np.nan
                out_amp[t, c] = 0.0
                continue
            k = 0
            vmax = -1.0
            for i in range(W):
                v = float(win[t, c, i])
                if v > vmax:
                    vmax = v
                    k = i
            if vmax - background < min_peak:
                out_row[t, c] = np.nan
                out_amp[t, c] = 0.0
                continue
            out_amp[t, c] = vmax
            if method == 2:
                th = background + thresh_frac * (vmax - background)
                sw = 0.0
                swr = 0.0
                for i in range(W):
                    e = float(win[t, c, i]) - th
                    if e > 0.0:
                        sw += e
                        swr += e * i
                out_row[t, c] = row0[t, c] + swr / sw
            elif k == 0 or k == W - 1:
                out_row[t, c] = row0[t, c] + k
            else:
                b = background - 0.5
                d = _subpixel(float(win[t, c, k - 1]) - b, vmax - b, float(win[t, c, k + 1]) - b, method)
                out_row[t, c] = row0[t, c] + k + d


@numba.njit(cache=True, nogil=True)
def peaks_in_frame(img, row_lo, row_hi, method, min_peak, background, thresh_frac, half, out_row, out_amp):
    """Sub-pixel stripe row per column of a full frame (rows [row_lo[c], row_hi[c]] searched)."""
    H, Wd = img.shape
    for c in range(Wd):
        lo = max(0, row_lo[c])
        hi = min(H - 1, row_hi[c])
        k = -1
        vmax = -1.0
        for r in range(lo, hi + 1):
            v = float(img[r, c])
            if v > vmax:
                vmax = v
                k = r
        if k < 0 or vmax - background < min_peak:
            out_row[c] = np.nan
            out_amp[c] = 0.0
            continue
        out_amp[c] = vmax
        if method == 2:
            th = background + thresh_frac * (vmax - background)
            sw = 0.0
            swr = 0.0
            for r in range(max(0, k - half), min(H - 1, k + half) + 1):
                e = float(img[r, c]) - th
                if e > 0.0:
                    sw += e
                    swr += e * r
            out_row[c] = swr / sw
        elif k == 0 or k == H - 1:
            out_row[c] = k
        else:
            b = background - 0.5
            out_row[c] = k + _subpixel(float(img[k - 1, c]) - b, vmax - b, float(img[k + 1, c]) - b, method)


# ----------------------------------------------------------------------------- LUT mapping and fusion


@numba.njit(cache=True, nogil=True)
def lut_columns(rows, lut_pos, lut_path, out_u, out_d, lut_tau=None, out_tau=None):
    """Map a stripe row per column through LUT_POSITION and LUT_PATH (linear in the row).

    rows (nt, ncol) float (NaN: none); luts (H, ncol) float32.  With ``lut_tau``
    (the ``<cam>_tick_offset`` table, same shape) and ``out_tau`` the tick
    offset is interpolated the same way (numba compiles the two cases apart).
    """
    nt, ncol = rows.shape
    H = lut_pos.shape[0]
    for t in range(nt):
        for c in range(ncol):
            r = rows[t, c]
            if not (r >= 0.0 and r <= H - 1):
                out_u[t, c] = np.nan
                out_d[t, c] = np.nan
                if lut_tau is not None:
                    out_tau[t, c] = np.nan
                continue
            r0 = int(r)
            if r0 >= H - 1:
                r0 = H - 2
            w = r - r0
            out_u[t, c] = (1.0 - w) * lut_pos[r0, c] + w * lut_pos[r0 + 1, c]
            out_d[t, c] = (1.0 - w) * lut_path[r0, c] + w * lut_path[r0 + 1, c]
            if lut_tau is not None:
                out_tau[t, c] = (1.0 - w) * lut_tau[r0, c] + w * lut_tau[r0 + 1, c]


@numba.njit(cache=True, nogil=True)
def splat_range(u, d, max_gap, acc, cnt):
    """Resample one camera's (u', D) samples onto the detector grid by linear interpolation.

    Consecutive valid columns whose u' differ by less than ``max_gap`` detector
    pixels span a segment; every integer detector pixel inside it receives the
    interpolated D (summed into ``acc``, counted in ``cnt``; (nt, npx)).
    """
    nt, ncol = u.shape
    npx = acc.shape[1]
    for t in range(nt):
        for c in range(ncol - 1):
            u0 = u[t, c]
            u1 = u[t, c + 1]
            d0 = d[t, c]
            d1 = d[t, c + 1]
            if not (u0 == u0 and u1 == u1 and d0 == d0 and d1 == d1):
                continue
            du = u1 - u0
            if abs(du) > max_gap:
                continue
            lo = min(u0, u1)
            hi = max(u0, u1)
            a = max(0, int(math.ceil(lo)))
            b = min(npx - 1, int(math.floor(hi)))
            for j in range(a, b + 1):
                if du != 0.0:
                    w = (j - u0) / du
                else:
                    w = 0.0
                acc[t, j] += d0 + w * (d1 - d0)
                cnt[t, j] += 1.0


@numba.njit(cache=True, nogil=True)
def fill_gaps(line, cnt, max_fill, out, flag):
    """Average, then fill gaps along each line by linear interpolation between valid neighbours.

    flag: 0 measured, 1 filled (gap <= max_fill pixels), 2 unknown (NaN).
    """
    nt, npx = line.shape
    for t in range(nt):
        last = -1
        for j in range(npx):
            if cnt[t, j] > 0:
                out[t, j] = line[t, j] / cnt[t, j]
                flag[t, j] = 0
                if last >= 0 and j - last > 1:
                    gap = j - last - 1
                    if gap <= max_fill:
                        v0 = out[t, last]
                        v1 = out[t, j]
                        for k in range(last + 1, j):
                            w = (k - last) / (j - last)
                            out[t, k] = v0 + w * (v1 - v0)
                            flag[t, k] = 1
                    else:
                        for k in range(last + 1, j):
                            out[t, k] = np.nan
                            flag[t, k] = 2
                elif last < 0:
                    for k in range(0, j):
                        out[t, k] = np.nan
                        flag[t, k] = 2
                last = j
        if last < 0:
            for k in range(npx):
                out[t, k] = np.nan
                flag[t, k] = 2
        else:
            for k in range(last + 1, npx):
                out[t, k] = np.nan
                flag[t, k] = 2


# ----------------------------------------------------------------------------- histograms (f_XL accumulator)


@numba.njit(cache=True, nogil=True)
def hist2d_add(D, A, valid, d_step, a_lo, a_step, hist):
    nd, na = hist.shape
    n = D.shape[0]
    for i in range(n):
        if not valid[i]:
            continue
        di = int(D[i] / d_step + 0.5)
        ai = int((A[i] - a_lo) / a_step)
        if di < 0 or di >= nd or ai < 0 or ai >= na:
            continue
        hist[di, ai] += 1


# ----------------------------------------------------------------------------- laser-sheet registration delay


@numba.njit(cache=True, nogil=True)
def register_columns(u, d, tau, h0, j0, out_u, out_d):
    """Resample per-column range samples along the belt onto X-ray ticks.

    ``u``, ``d``, ``tau`` (nh, ncol): the samples of CCD frames ``h0 .. h0 + nh - 1``
    (NaN: none); the sample of frame k belongs to X-ray tick ``s_k = k + tau``.
    For each output tick ``j = j0 + i`` (``out_u``, ``out_d`` (nj, ncol)) and
    column, in this order of precedence:

    1. a sample with ``s_k == j`` exactly is copied (so tau = 0 is the identity);
    2. else the first pair of consecutive valid samples with ``s_k <= j <= s_k+1``
       is interpolated linearly in tick;
    3. else the nearest valid sample within half a tick is copied (a stripe end
       or a dropped frame next to it; the later one on a tie);
    4. else NaN.

    Two passes over the samples in memory order (single samples, then pairs;
    each reaches the one or two ticks it spans): O(nh * ncol).
    """
    nh, ncol = u.shape
    nj = out_u.shape[0]
    level = np.zeros((nj, ncol), np.int8)   # 0 unset, 1 nearest, 2 pair, 3 exact
    best = np.full((nj, ncol), 0.5)
    out_u[:, :] = np.nan
    out_d[:, :] = np.nan
    # frames outer, columns inner: the (frame, column) arrays are read in memory order
    for k in range(nh):
        for c in range(ncol):
            tk = tau[k, c]
            if not (tk == tk and u[k, c] == u[k, c] and d[k, c] == d[k, c]):
                continue
            s = (h0 + k) + tk
            i = int(math.floor(s + 0.5)) - j0
            if i < 0 or i >= nj:
                continue
            if s == j0 + i:
                if level[i, c] < 3:
                    level[i, c] = 3
                    out_u[i, c] = u[k, c]
                    out_d[i, c] = d[k, c]
            else:
                e = abs(s - (j0 + i))
                if level[i, c] <= 1 and e <= best[i, c]:
                    level[i, c] = 1
                    best[i, c] = e
                    out_u[i, c] = u[k, c]
                    out_d[i, c] = d[k, c]
    for k in range(nh - 1):
        for c in range(ncol):
            t0 = tau[k, c]
            t1 = tau[k + 1, c]
            if not (t0 == t0 and t1 == t1 and u[k, c] == u[k, c] and d[k, c] == d[k, c]
                    and u[k + 1, c] == u[k + 1, c] and d[k + 1, c] == d[k + 1, c]):
                continue
            s0 = (h0 + k) + t0
            s1 = (h0 + k + 1) + t1
            if not s1 > s0:
                continue
            ia = max(0, int(math.ceil(s0)) - j0)
            ib = min(nj - 1, int(math.floor(s1)) - j0)
            for i in range(ia, ib + 1):
                if level[i, c] >= 2:
                    continue
                w = ((j0 + i) - s0) / (s1 - s0)
                level[i, c] = 2
                out_u[i, c] = (1.0 - w) * u[k, c] + w * u[k + 1, c]
                out_d[i, c] = (1.0 - w) * d[k, c] + w * d[k + 1, c]


# ----------------------------------------------------------------------------- running median


@numba.njit(cache=True, nogil=True)
def running_median_rows(a, size, out):  # pragma: no cover - compiled
    """Median over ``size`` consecutive samples of each row of ``a`` (edges: nearest sample repeated).

    Exactly ``scipy.ndimage.median_filter(a, size=(1, size), mode="nearest")`` for finite input:
    the window of sample i is ``i - size // 2 .. i - size // 2 + size - 1`` (indices clamped) and
    the value is the element of rank ``size // 2`` of the sorted window.  The window is kept sorted:
    each step removes the sample that leaves and inserts the one that enters (O(size)).
    """
    n_rows, n = a.shape
    h = size // 2
    win = np.empty(size)
    for r in range(n_rows):
        row = a[r]
        # window of sample 0: indices -h .. size - 1 - h, clamped to 0 .. n - 1
        for k in range(size):
            j = k - h
            if j < 0:
                j = 0
            elif j > n - 1:
                j = n - 1
            x = row[j]
            # insertion sort
            m = k
            while m > 0 and win[m - 1] > x:
                win[m] = win[m - 1]
                m -= 1
            win[m] = x
        out[r, 0] = win[h]
        for i in range(1, n):
            jo = i - 1 - h
            if jo < 0:
                jo = 0
            elif jo > n - 1:
                jo = n - 1
            ji = i - h + size - 1
            if ji > n - 1:
                ji = n - 1
            elif ji < 0:
                ji = 0
            xo = row[jo]
            xi = row[ji]
            if xo != xi:
                # remove xo (any copy: equal values are interchangeable)
                m = 0
                while win[m] != xo:
                    m += 1
                while m < size - 1:
                    win[m] = win[m + 1]
                    m += 1
                # insert xi
                m = size - 1
                while m > 0 and win[m - 1] > xi:
                    win[m] = win[m - 1]
                    m -= 1
                win[m] = xi
            out[r, i] = win[h]
