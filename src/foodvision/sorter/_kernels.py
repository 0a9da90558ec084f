"""Compiled kernels of the sorter (numba, ``cache=True``, ``nogil=True``).

Private: :mod:`foodvision.sorter.stream` and :mod:`foodvision.sorter.pipeline`
validate their input and call these.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["threshold_block", "flat_field_crop", "rbf_decision", "component_stats", "boundary_pairs"]


@njit(cache=True, nogil=True)
def threshold_block(img, thr_col, fg, bg_sum, bg_cnt):  # pragma: no cover - compiled
    """One pass over a block: foreground map and per-column background statistics.

    ``fg[r, c] = img[r, c] < thr_col[c]``; for the other pixels ``bg_sum[c]``
    and ``bg_cnt[c]`` accumulate the value and the count.  Returns
    ``(n_foreground, n_saturated)``.
    """
    n, w = img.shape
    for c in range(w):
        bg_sum[c] = 0.0
        bg_cnt[c] = 0
    n_fg = 0
    n_sat = 0
    for r in range(n):
        for c in range(w):
            v = img[r, c]
            if v == 255:
                n_sat += 1
            if v < thr_col[c]:
                fg[r, c] = 1
                n_fg += 1
            else:
                fg[r, c] = 0
                bg_sum[c] += v
                bg_cnt[c] += 1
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
