"""Circularly symmetric Gabor filters (section 5.3.2; Porter and Canagarajah 1997).

Definitions (SPEC-NOTES "Texture features"):

* Kernel ``h(x, y) = g(x, y) exp(2 pi j F sqrt(x^2 + y^2))`` (eq. 5.7 with the
  square root restored), ``g(x, y) = exp(-(x^2 + y^2) / (2 sigma^2)) / (2 pi sigma^2)``
  (eq. 5.6 with lambda = 1), sampled at integer pixel offsets on the square
  ``|x|, |y| <= R = ceil(3 sigma)`` (three standard deviations, as
  ``skimage.filters.gabor_kernel``) and zero outside.  The sampled kernel has
  the full symmetry of the pixel grid, so the features are exactly invariant
  to 90-degree rotations and flips (up to floating-point rounding).
* ``sigma`` from eq. 5.8 with bandwidth B = 1 octave:
  ``F sigma = sqrt(2 ln 2) / (2 pi) * 3 = 0.5622``.
* F = sqrt(2) * {1/4, 1/8, 1/16, 1/32} cycles/pixel; sigma = 1.59, 3.18, 6.36,
  12.72 pixels; R = 5, 10, 20, 39.
* **Background**: before filtering, the foreground mean is subtracted and every
  pixel outside the foreground (and outside the image) is set to 0, i.e. the
  fragment is seen on a uniform background at its own mean grey value.  The
  fragment's outline then does not ring as a texture edge, the features do not
  depend on how much background the caller's crop holds, and they are invariant
  to an additive grey offset (brightness is measured by the histogram family).
* ``G = I * h`` (linear convolution, computed exactly by a zero-padded FFT; eq.
  5.9 convolves with h*, which for a real image gives the conjugate of G and
  the same |G|).
* Features (eq. 5.10 with means, SPEC-NOTES): the mean and the population
  standard deviation of |G| over the foreground pixels, in grey levels.

Computation (float32, OpenCV/IPP DFTs): each frequency needs a DFT grid of at
least (h + R) x (w + R) so that nothing wraps into the h x w fragment; the four
frequencies are grouped onto one or two grids (the cheapest grouping by a
measured cost model, e.g. 128 x 128 for F = sqrt(2)/4, /8, /16 and 144 x 144 for
sqrt(2)/32 on a 100 x 100 fragment).  Per grid one forward DFT; per frequency the
product with the cached filter spectrum (stored by half: its real and imaginary
parts are even), one complex inverse DFT and one pass for the two moments
(float64 sums of the float32 |G|).  Relative error ~1e-7 against a float64
direct convolution.  Which grid a frequency lands on can depend on which other
frequencies are asked for, so a subset may differ from the full vector in the
7th digit.

Reference: R. Porter, N. Canagarajah, "Robust rotation-invariant texture
classification: wavelet, Gabor filter and GMRF based schemes", IEE Proc.
Vision, Image and Signal Processing 144(3), 180-188, 1997; A. K. Jain, F. Farrokhnia, "Unsupervised texture
segmentation using Gabor filters", Pattern Recognition 24(12), 1167-1186, 1991,
doi:10.1016/0031-3203(91)90143-S.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import cv2
import numpy as np
import scipy.fft as sfft

from foodvision._validation import check_positive
from foodvision.texture import _kernels
from foodvision.texture._fragment import Fragment, prepare
from foodvision.texture._names import FEATURE_FAMILIES, GABOR_FREQUENCIES, GABOR_LABELS

__all__ = ["gabor_kernel", "gabor_features", "gabor_magnitude", "F_SIGMA", "N_STDS"]

#: F * sigma for a one-octave bandwidth (eq. 5.8 with B = 1).
F_SIGMA: float = math.sqrt(2.0 * math.log(2.0)) / (2.0 * math.pi) * 3.0
#: Half-width of the sampled kernel in standard deviations.
N_STDS: float = 3.0


def _radius(frequency: float) -> int:
    return int(math.ceil(N_STDS * F_SIGMA / frequency))


def gabor_kernel(frequency: float) -> np.ndarray:
    """The sampled circularly symmetric Gabor kernel of centre frequency ``frequency``.

    Parameters
    ----------
    frequency : float
        Centre frequency F in cycles/pixel (> 0).

    Returns
    -------
    h : (2R + 1, 2R + 1) complex128 ndarray
        ``h[R + y, R + x] = g(x, y) exp(2 pi j F sqrt(x^2 + y^2))`` with sigma =
        0.5622 / F and R = ceil(3 sigma).

    References
    ----------
    Porter and Canagarajah 1997 (IEE Proc. Vision, Image and Signal Processing 144(3)).
    """
    f = check_positive(frequency, "frequency")
    sigma = F_SIGMA / f
    r = _radius(f)
    y, x = np.mgrid[-r:r + 1, -r:r + 1].astype(np.float64)
    rho = np.hypot(x, y)
    g = np.exp(-(rho ** 2) / (2.0 * sigma ** 2)) / (2.0 * math.pi * sigma ** 2)
    return g * np.exp(2j * math.pi * f * rho)


def _spectrum(shape: tuple[int, int], label_index: int) -> np.ndarray:
    """DFT of the kernel centred at (0, 0) (wrapped) on a DFT grid of ``shape``, divided by its size.

    complex128 (P, Q).  The sampled kernel's real and imaginary parts are even in
    x and in y, so this spectrum is ``A + jB`` with A, B real and even in each
    frequency index.
    """
    k = gabor_kernel(GABOR_FREQUENCIES[label_index])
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


_RADII = tuple(_radius(f) for f in GABOR_FREQUENCIES)


@lru_cache(maxsize=4096)
def _grids(h: int, w: int, which: tuple[int, ...]) -> tuple[tuple[tuple[int, int], tuple[int, ...]], ...]:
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
            shape = _fft_shape(h, w, max(_RADII[i] for i in g))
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


def _plan(want: frozenset[str]) -> tuple[int, ...] | None:
    """Indices of the frequencies asked for (ascending kernel radius), or None."""
    which = tuple(i for i, k in enumerate(GABOR_LABELS)
                  if f"gabor_mean_f{k}" in want or f"gabor_std_f{k}" in want)
    return which or None


def _into(image: np.ndarray, mask: np.ndarray, use_mask: bool, mean: float, n: int, which: tuple[int, ...],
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
    for shape, idx in _grids(h, w, which):
        b = _buffers(shape)
        _kernels.fill_centered32(image, mask, use_mask, mean, b.x_f)
        cv2.dft(b.x_3, b.spec_3, flags=cv2.DFT_COMPLEX_OUTPUT)
        for i in idx:
            qa, qb = _half_spectrum(shape, i)
            _kernels.spectrum_product(b.spec_f, qa, qb, b.prod_f)
            cv2.idft(b.prod_3, b.resp, flags=cv2.DFT_COMPLEX_OUTPUT)
            out[offset + 2 * i], out[offset + 2 * i + 1] = _kernels.abs_moments(b.resp_f, mask, use_mask, h, w, n)


def _values(frag: Fragment, plan: tuple[int, ...]) -> np.ndarray:
    """The 8 values (mean, std per frequency; frequencies not in ``plan`` give 0s)."""
    out = np.zeros(8)
    _into(frag.image, frag.mask, frag.use_mask, frag.grey_mean, frag.n_foreground, plan, out)
    return out


def gabor_magnitude(image, mask=None, frequency: float = GABOR_FREQUENCIES[0]) -> np.ndarray:
    """|G|, the magnitude of the circular Gabor response, with the background treatment above.

    Parameters
    ----------
    image : (H, W) uint8 ndarray
    mask : (H, W) bool ndarray, optional
    frequency : float
        Centre frequency in cycles/pixel.

    Returns
    -------
    magnitude : (H, W) float64 ndarray
        |G| in grey levels at every pixel of the image (also the background).
    """
    from foodvision._validation import check_image_uint8
    from foodvision.texture._fragment import check_mask

    img = check_image_uint8(image)
    m = np.ones(img.shape, dtype=bool) if mask is None else check_mask(mask, img.shape)
    if not m.any():
        raise ValueError("mask has no foreground pixel; pass mask=None for the whole image")
    kern = gabor_kernel(frequency)
    r = (kern.shape[0] - 1) // 2
    h, w = img.shape
    shape = (sfft.next_fast_len(h + r), sfft.next_fast_len(w + r))
    x = np.zeros(shape)
    x[:h, :w] = np.where(m, img - img[m].mean(), 0.0)
    grid = np.zeros(shape, dtype=np.complex128)
    grid[np.ix_(np.arange(-r, r + 1) % shape[0], np.arange(-r, r + 1) % shape[1])] = kern
    return np.abs(sfft.ifft2(sfft.fft2(x) * sfft.fft2(grid)))[:h, :w]


def gabor_features(image, mask=None) -> np.ndarray:
    """The 8 circular-Gabor features: mean and std of |G| for F = sqrt(2)/4, /8, /16, /32.

    Parameters
    ----------
    image : (H, W) uint8 ndarray
    mask : (H, W) bool ndarray, optional

    Returns
    -------
    features : (8,) float64 ndarray
        In the order of ``FEATURE_FAMILIES["gabor"]``, grey levels.

    Notes
    -----
    Definitions, background treatment and references in the module docstring.
    """
    return _values(prepare(image, mask), _plan(frozenset(FEATURE_FAMILIES["gabor"])))
