"""Compiled kernels of the sorter (numba, ``cache=True``, ``nogil=True``).

Private: :mod:`foodvision.sorter.stream` and :mod:`foodvision.sorter.pipeline`
validate their input and call these.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["threshold_block", "flat_field_crop", "rbf_decision", "component_stats", "component_stats_runs",
           "boundary_pairs", "fill_holes_solidity"]


@njit(cache=True, nogil=True)
def threshold_block(img, thr_col, fg, bg_sum, bg_cnt):  # pragma: no cover - compiled
    """One pass over a block: foreground map and per-column background statistics.

    ``fg[r, c] = img[r, c] < thr_col[c]``; for the other pixels ``bg_sum[c]``
    and ``bg_cnt[c]`` accumulate the value and the count.  Returns
    ``(n_foreground, n_saturated)``.  Branch-free inner loop (integer
    accumulators, vectorised by LLVM): the sums are exact, as with a float64
    accumulator.
    """
    n, w = img.shape
    acc = np.zeros(w, np.int64)
    cnt = np.zeros(w, np.int64)
    n_fg = 0
    n_sat = 0
    for r in range(n):
        row = img[r]
        fr = fg[r]
        for c in range(w):
            v = np.int32(row[c])
            f = np.int32(v < thr_col[c])
            fr[c] = np.uint8(f)
            n_fg += f
            n_sat += np.int32(v == 255)
            b = 1 - f
            acc[c] += v * b
            cnt[c] += b
    for c in range(w):
        bg_sum[c] = acc[c]
        bg_cnt[c] = cnt[c]
    return n_fg, n_sat


@njit(cache=True, nogil=True)
def flat_field_crop(img, gain, out):  # pragma: no cover - compiled
    """``out[r, c] = clip(round(img[r, c] * gain[c]), 0, 255)`` (uint8)."""
    n, w = img.shape
    for r in range(n):
        for c in range(w):
            v = img[r, c] * gain[c] + 0.5
            if v > 255.0:
                v = 255.0
            out[r, c] = np.uint8(v)


@njit(cache=True, nogil=True)
def rbf_decision(F, mean, scale, sv, coef, intercept, gamma, out, zmax):  # pragma: no cover - compiled
    """Standardise rows of ``F`` and evaluate a binary RBF-SVM decision function.

    ``out[i] = sum_j coef[j] exp(-gamma |z_i - sv_j|^2) + intercept`` with
    ``z_i = (F_i - mean) / scale``; ``zmax[i] = max_k |z_ik|``.
    """
    n, d = F.shape
    m = sv.shape[0]
    z = np.empty(d)
    for i in range(n):
        zm = 0.0
        for k in range(d):
            z[k] = (F[i, k] - mean[k]) / scale[k]
            a = abs(z[k])
            if a > zm:
                zm = a
        zmax[i] = zm
        s = 0.0
        for j in range(m):
            d2 = 0.0
            for k in range(d):
                t = z[k] - sv[j, k]
                d2 += t * t
            s += coef[j] * np.exp(-gamma * d2)
        out[i] = s + intercept


@njit(cache=True, nogil=True)
def component_stats(labels, n):  # pragma: no cover - compiled
    """Per-label statistics of a label image (labels 1..n-1; 0 is background).

    Returns ``stats`` of shape (n, 7): area, top, bottom, left, right (inclusive),
    sum of rows, sum of columns.
    """
    h, w = labels.shape
    st = np.zeros((n, 7), np.float64)
    for q in range(n):
        st[q, 1] = h
        st[q, 3] = w
        st[q, 2] = -1
        st[q, 4] = -1
    for r in range(h):
        for c in range(w):
            q = labels[r, c]
            if q > 0:
                st[q, 0] += 1
                if r < st[q, 1]:
                    st[q, 1] = r
                if r > st[q, 2]:
                    st[q, 2] = r
                if c < st[q, 3]:
                    st[q, 3] = c
                if c > st[q, 4]:
                    st[q, 4] = c
                st[q, 5] += r
                st[q, 6] += c
    return st


@njit(cache=True, nogil=True)
def component_stats_runs(labels, words, n):  # pragma: no cover - compiled
    """:func:`component_stats` by runs: ``words`` is ``labels`` viewed as uint64 (several labels per word),
    so that background is skipped a word at a time and each run of one label is added at once.

    Same result as :func:`component_stats` (integer sums, exact).
    """
    h, w = labels.shape
    k = w // words.shape[1]
    area = np.zeros(n, np.int64)
    top = np.full(n, h, np.int64)
    bot = np.full(n, -1, np.int64)
    left = np.full(n, w, np.int64)
    right = np.full(n, -1, np.int64)
    sr = np.zeros(n, np.int64)
    sc = np.zeros(n, np.int64)
    for r in range(h):
        row = labels[r]
        wr = words[r]
        c = 0
        while c < w:
            if c % k == 0 and wr[c // k] == 0:
                c += k
                continue
            q = row[c]
            if q == 0:
                c += 1
                continue
            c0 = c
            while c < w and row[c] == q:
                c += 1
            ln = c - c0
            area[q] += ln
            if top[q] > r:
                top[q] = r
            bot[q] = r
            if c0 < left[q]:
                left[q] = c0
            if c - 1 > right[q]:
                right[q] = c - 1
            sr[q] += r * ln
            sc[q] += (c0 + c - 1) * ln // 2
    st = np.empty((n, 7), np.float64)
    for q in range(n):
        st[q, 0] = area[q]
        st[q, 1] = top[q]
        st[q, 2] = bot[q]
        st[q, 3] = left[q]
        st[q, 4] = right[q]
        st[q, 5] = sr[q]
        st[q, 6] = sc[q]
    return st


@njit(cache=True, nogil=True)
def fill_holes_solidity(mask, filled):  # pragma: no cover - compiled
    """Fill the holes of a mask and measure the filled mask's area and convex-hull area.

    ``mask`` (H, W) uint8 0/1; ``filled`` (H, W) bool receives the mask with
    every background pixel not 4-connected to the border set (the result of
    a 4-connected flood fill of the background from outside the crop).
    Returns ``(area, hull_area)``: the filled pixel count and the area of
    the convex hull of the filled pixels' centres (the hull of each row's
    first and last pixel, Andrew's monotone chain, shoelace area: exact for
    integer coordinates).
    """
    h, w = mask.shape
    # background outside a row's first..last foreground pixel reaches the border along the row;
    # only the background between them (the candidates) can be a hole: flood those 4-connected
    # to a known outside pixel (or to the top or bottom border)
    px = np.empty(2 * h, np.int64)
    py = np.empty(2 * h, np.int64)
    first = np.full(h, w, np.int64)
    last = np.full(h, -1, np.int64)
    m = 0
    for r in range(h):
        f0 = -1
        f1 = -1
        for c in range(w):
            if mask[r, c]:
                if f0 < 0:
                    f0 = c
                f1 = c
        for c in range(w):
            filled[r, c] = f0 >= 0 and f0 <= c <= f1
        if f0 >= 0:
            first[r] = f0
            last[r] = f1
            py[m] = r
            px[m] = f0
            m += 1
            if f1 != f0:
                py[m] = r
                px[m] = f1
                m += 1
    stack = np.empty(h * w + 1, np.int64)
    for r in range(h):
        for c in range(first[r] + 1, last[r]):
            if mask[r, c] or not filled[r, c]:
                continue
            if r == 0 or r == h - 1 or not filled[r - 1, c] or not filled[r + 1, c]:
                filled[r, c] = False
                top = 1
                stack[0] = r * w + c
                while top > 0:
                    top -= 1
                    p = stack[top]
                    y = p // w
                    x = p - y * w
                    if y > 0 and not mask[y - 1, x] and filled[y - 1, x]:
                        filled[y - 1, x] = False
                        stack[top] = p - w
                        top += 1
                    if y < h - 1 and not mask[y + 1, x] and filled[y + 1, x]:
                        filled[y + 1, x] = False
                        stack[top] = p + w
                        top += 1
                    if not mask[y, x - 1] and filled[y, x - 1]:
                        filled[y, x - 1] = False
                        stack[top] = p - 1
                        top += 1
                    if not mask[y, x + 1] and filled[y, x + 1]:
                        filled[y, x + 1] = False
                        stack[top] = p + 1
                        top += 1
    area = 0
    for r in range(h):
        for c in range(first[r], last[r] + 1):
            area += filled[r, c]
    if m < 3:
        return area, 0.0
    hy = np.empty(2 * m, np.int64)
    hx = np.empty(2 * m, np.int64)
    k = 0
    for i in range(m):                        # lower chain
        while k >= 2 and ((hy[k - 1] - hy[k - 2]) * (px[i] - hx[k - 2]) -
                          (hx[k - 1] - hx[k - 2]) * (py[i] - hy[k - 2])) <= 0:
            k -= 1
        hy[k] = py[i]
        hx[k] = px[i]
        k += 1
    lo = k + 1
    for i in range(m - 2, -1, -1):            # upper chain
        while k >= lo and ((hy[k - 1] - hy[k - 2]) * (px[i] - hx[k - 2]) -
                           (hx[k - 1] - hx[k - 2]) * (py[i] - hy[k - 2])) <= 0:
            k -= 1
        hy[k] = py[i]
        hx[k] = px[i]
        k += 1
    a2 = 0
    for i in range(k - 1):
        a2 += hy[i] * hx[i + 1] - hx[i] * hy[i + 1]
    return area, 0.5 * abs(a2)


@njit(cache=True, nogil=True)
def boundary_pairs(row0, last_ids, out):  # pragma: no cover - compiled
    """8-connected contacts between the first line of a block and the last line of the previous one.

    ``row0``: labels of the new block's first line (0 = background); ``last_ids``:
    open-object id of each pixel of the previous block's last line (-1 = none).
    Writes ``(label, id)`` pairs into ``out`` (shape (3 * width, 2)); returns their count
    (with repetitions).
    """
    w = row0.shape[0]
    m = 0
    for c in range(w):
        lab = row0[c]
        if lab > 0:
            for dc in range(-1, 2):
                cc = c + dc
                if 0 <= cc < w and last_ids[cc] >= 0:
                    out[m, 0] = lab
                    out[m, 1] = last_ids[cc]
                    m += 1
    return m
