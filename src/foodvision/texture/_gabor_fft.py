"""The circular Gabor features' computation: sampled kernels, DFT grids, filter spectra, the moments of |G|.

Private: :mod:`foodvision.texture.gabor` (definitions, public functions) and
:func:`foodvision.texture.extract` call :func:`moments_into`.  The computation
is described in the docstring of :mod:`foodvision.texture.gabor` ("Computation").
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import cv2
import numpy as np
import scipy.fft as sfft

from foodvision.texture import _kernels
from foodvision.texture._names import GABOR_FREQUENCIES

__all__ = ["F_SIGMA", "N_STDS", "RADII", "kernel_radius", "sampled_kernel", "grids", "moments_into"]

#: F * sigma for a one-octave bandwidth (eq. 5.8 with B = 1).
F_SIGMA: float = math.sqrt(2.0 * math.log(2.0)) / (2.0 * math.pi) * 3.0
#: Half-width of the sampled kernel in standard deviations.
N_STDS: float = 3.0


def kernel_radius(frequency: float) -> int:
    """R = ceil(3 sigma) of the kernel of centre frequency ``frequency`` (cycles/pixel)."""
    return int(math.ceil(N_STDS * F_SIGMA / frequency))


def sampled_kernel(frequency: float) -> np.ndarray:
    """The sampled kernel of :func:`foodvision.texture.gabor.gabor_kernel` (``frequency`` > 0, unchecked)."""
    sigma = F_SIGMA / frequency
    r = kernel_radius(frequency)
    y, x = np.mgrid[-r:r + 1, -r:r + 1].astype(np.float64)
    rho = np.hypot(x, y)
    g = np.exp(-(rho ** 2) / (2.0 * sigma ** 2)) / (2.0 * math.pi * sigma ** 2)
    return g * np.exp(2j * math.pi * frequency * rho)


def _spectrum(shape: tuple[int, int], label_index: int) -> np.ndarray:
    """DFT of the kernel centred at (0, 0) (wrapped) on a DFT grid of ``shape``, divided by its size.

    complex128 (P, Q).  The sampled kernel's real and imaginary parts are even in
    x and in y, so this spectrum is ``A + jB`` with A, B real and even in each
    frequency index.
    """
    k = sampled_kernel(GABOR_FREQUENCIES[label_index])
    r = (k.shape[0] - 1) // 2
    # On a grid smaller than the kernel (P < 2R + 1) taps d and d - P would share a cell.  Only
    # offsets |d| <= h - 1 <= P - R - 1 reach the h x w block (P >= h + R), and these are all
    # <= (P - 1) // 2 then, so the taps beyond are dropped: the wrapped kernel stays even (its
    # spectrum A + jB with A, B even, which the half storage relies on) and G is unchanged.
    ry, rx = min(r, (shape[0] - 1) // 2), min(r, (shape[1] - 1) // 2)
    grid = np.zeros(shape, dtype=np.complex128)
    grid[np.ix_(np.arange(-ry, ry + 1) % shape[0], np.arange(-rx, rx + 1) % shape[1])] = \
        k[r - ry:r + ry + 1, r - rx:r + rx + 1]
    return sfft.fft2(grid) / (shape[0] * shape[1])


@lru_cache(maxsize=512)
def _half_spectrum(shape: tuple[int, int], label_index: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) = real and imaginary part of :func:`_spectrum` on rows ``0 .. P/2``, float32 (the other
    rows are their mirror).  At most 512 are cached (~85 kB each for a 144 x 144 grid)."""
    spec = _spectrum(shape, label_index)
    p = shape[0] // 2 + 1
    qa = np.ascontiguousarray(spec.real[:p], dtype=np.float32)
    qb = np.ascontiguousarray(spec.imag[:p], dtype=np.float32)
    qa.setflags(write=False)
    qb.setflags(write=False)
    return qa, qb


#: DFT sizes of the grid and OpenCV's (IPP's) measured cost of a complex inverse 2-D DFT at that
#: size, in ns per point (2-core Xeon, float32; for 112 = 16 x 7 the value measured inside ``extract``,
#: where it is slower than alone and 128 wins).  Only even sizes (the filter spectra are stored
#: by half, rows 0 .. P/2).  A fragment's grid per axis is the smallest size >= its extent +
#: the kernel radius; beyond the table, the next even ``cv2.getOptimalDFTSize``.
_COST: dict[int, float] = {16: 5.9, 24: 5.6, 32: 2.4, 40: 3.0, 48: 2.7, 56: 2.45, 64: 1.43, 72: 2.41, 80: 2.08,
                           96: 1.96, 104: 2.13, 112: 2.2, 128: 1.72, 144: 1.95, 160: 1.72, 176: 1.85,
                           192: 1.95, 224: 2.03, 240: 1.79, 256: 1.99, 288: 2.39, 320: 2.22}
_LADDER: tuple[int, ...] = tuple(sorted(_COST))
#: Fixed costs (ns) per forward DFT (fill, DFT call) and per filter (product, inverse DFT, moments),
#: and the forward DFT's cost relative to a complex inverse of the same size (measured).
_FWD_FIXED, _INV_FIXED, _FWD_REL = 4000.0, 2500.0, 0.95


def _fast_len(n: int) -> int:
    for p in _LADDER:
        if p >= n:
            return p
    m = cv2.getOptimalDFTSize(n)
    while m % 2:
        m = cv2.getOptimalDFTSize(m + 1)
    return m


def _fft_shape(h: int, w: int, radius: int) -> tuple[int, int]:
    """DFT grid with no wrap-around into the h x w block (>= h + R by >= w + R), sizes from _LADDER."""
    return _fast_len(h + radius), _fast_len(w + radius)


def _inv_cost(shape: tuple[int, int]) -> float:
    p, q = shape
    return p * q * (_COST.get(p, 2.3) + _COST.get(q, 2.3)) / 2.0


#: Kernel radius of each frequency of GABOR_FREQUENCIES.
RADII = tuple(kernel_radius(f) for f in GABOR_FREQUENCIES)


@lru_cache(maxsize=4096)
def grids(h: int, w: int, which: tuple[int, ...]) -> tuple[tuple[tuple[int, int], tuple[int, ...]], ...]:
    """How to group the frequencies ``which`` onto DFT grids for an h x w fragment.

    Each frequency needs a grid of at least (h + R, w + R) (R its kernel radius);
    a group shares one forward DFT at the grid of its largest radius.  Among the
    2^(k-1) ways of cutting the frequencies (sorted by radius) into consecutive
    groups, the cheapest by the cost model above.  Returns ``((shape, indices), ...)``.
    """
    best, best_cost = None, math.inf
    k = len(which)
    for cuts in range(1 << max(k - 1, 0)):
        groups, cur = [], [which[0]]
        for j in range(1, k):
            if cuts >> (j - 1) & 1:
                groups.append(cur)
                cur = []
            cur.append(which[j])
        groups.append(cur)
        plan, cost = [], 0.0
        for g in groups:
            shape = _fft_shape(h, w, max(RADII[i] for i in g))
            inv = _inv_cost(shape)
            cost += _FWD_FIXED + _FWD_REL * inv + len(g) * (_INV_FIXED + inv)
            plan.append((shape, tuple(g)))
        if cost < best_cost:
            best, best_cost = tuple(plan), cost
    return best


class _Buffers:
    """Views, for one DFT grid shape, on a per-thread work area (no allocation per fragment)."""

    __slots__ = ("x_f", "x_3", "spec_3", "spec_f", "prod_f", "prod_3", "resp", "resp_f")

    def __init__(self, mem: np.ndarray, shape: tuple[int, int]) -> None:
        p, q = shape
        n = 2 * p * q
        self.x_f = mem[:n].reshape(p, 2 * q)                      # complex (P, Q) as float32 pairs
        self.x_3 = self.x_f.reshape(p, q, 2)                      # OpenCV's 2-channel layout
        self.spec_3 = mem[n:2 * n].reshape(p, q, 2)
        self.spec_f = self.spec_3.reshape(p, 2 * q)
        self.prod_f = mem[2 * n:3 * n].reshape(p, 2 * q)
        self.prod_3 = self.prod_f.reshape(p, q, 2)
        self.resp = mem[3 * n:4 * n].reshape(p, q, 2)
        self.resp_f = self.resp.reshape(p, 2 * q)


_TLS = threading.local()


def _buffers(shape: tuple[int, int]) -> _Buffers:
    """This thread's work arrays for ``shape`` (all shapes share one area, grown to the largest)."""
    need = 8 * shape[0] * shape[1]
    mem = getattr(_TLS, "mem", None)
    if mem is None or mem.size < need:
        mem = _TLS.mem = np.empty(max(need, 8 * 160 * 160), dtype=np.float32)
        _TLS.views = {}
    views = _TLS.views
    b = views.get(shape)
    if b is None:
        b = views[shape] = _Buffers(mem, shape)
    return b


def moments_into(image: np.ndarray, mask: np.ndarray, use_mask: bool, mean: float, n: int, which: tuple[int, ...],
          out: np.ndarray, offset: int = 0) -> None:
    """Write mean and std of |G| of the frequencies ``which`` into ``out[offset + 2 i], out[offset + 2 i + 1]``.

    ``image``/``mask``: the cropped fragment; ``mean``, ``n``: its foreground mean
    and pixel count.  Per DFT grid: one forward DFT (OpenCV; a complex input with
    zero imaginary part: IPP's complex transform is faster than its real one plus
    unpacking); per frequency: the product with the cached half of the filter
    spectrum, one complex inverse DFT (the real and imaginary parts of G = I * h
    come out of one transform), then one pass for the moments of |G|.
    """
    h, w = image.shape
    for shape, idx in grids(h, w, which):
        b = _buffers(shape)
        _kernels.fill_centered32(image, mask, use_mask, mean, b.x_f)
        cv2.dft(b.x_3, b.spec_3, flags=cv2.DFT_COMPLEX_OUTPUT)
        for i in idx:
            qa, qb = _half_spectrum(shape, i)
            _kernels.spectrum_product(b.spec_f, qa, qb, b.prod_f)
            cv2.idft(b.prod_3, b.resp, flags=cv2.DFT_COMPLEX_OUTPUT)
            out[offset + 2 * i], out[offset + 2 * i + 1] = _kernels.abs_moments(b.resp_f, mask, use_mask, h, w, n)
