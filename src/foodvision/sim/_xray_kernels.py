"""Numba kernels of the twin's X-ray detector: blurred mean photons per energy bin, Poisson draws, energy sum.

Private: :mod:`foodvision.sim.xray_physics` validates inputs and calls these with contiguous arrays.
"""

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def blurred_poisson_signal(lam, w, taps, seed, noise):
    """``out[t, j] = sum_k w_k n_k`` with ``n_k ~ Poisson(sum_o taps[o] lam[t, j + o - h, k])`` (edges clamped).

    ``lam`` (nt, n, K) mean absorbed photons per bin before the screen blur, ``w`` (K,) energy weights,
    ``taps`` (2h + 1,) the normalised blur kernel along the pixels; ``noise`` False returns the mean.
    """
    np.random.seed(seed)
    nt, n, nk = lam.shape
    h = taps.shape[0] // 2
    out = np.empty((nt, n))
    for t in range(nt):
        for j in range(n):
            s = 0.0
            for k in range(nk):
                m = 0.0
                for o in range(taps.shape[0]):
                    jj = min(max(j + o - h, 0), n - 1)
                    m += taps[o] * lam[t, jj, k]
                if noise:
                    s += w[k] * np.random.poisson(m)
                else:
                    s += w[k] * m
            out[t, j] = s
    return out
