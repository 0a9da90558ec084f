"""Numerical kernels of the laser-sheet registration delay (private; numba, ``cache=True``).

Nothing here validates its input: :mod:`foodvision.xray.range` does.  Arrays
are C-contiguous float64 unless stated.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def lut_columns_delay(rows, lut_pos, lut_path, lut_tau, out_u, out_d, out_tau):
    """As ``_kernels.lut_columns`` plus the tick-offset table, linear in the sub-pixel row."""
    nt, ncol = rows.shape
    H = lut_pos.shape[0]
    for t in range(nt):
        for c in range(ncol):
            r = rows[t, c]
            if not (r >= 0.0 and r <= H - 1):
                out_u[t, c] = np.nan
                out_d[t, c] = np.nan
                out_tau[t, c] = np.nan
                continue
            r0 = int(r)
            if r0 >= H - 1:
                r0 = H - 2
            w = r - r0
            out_u[t, c] = (1.0 - w) * lut_pos[r0, c] + w * lut_pos[r0 + 1, c]
            out_d[t, c] = (1.0 - w) * lut_path[r0, c] + w * lut_path[r0 + 1, c]
            out_tau[t, c] = (1.0 - w) * lut_tau[r0, c] + w * lut_tau[r0 + 1, c]


@numba.njit(cache=True)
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
