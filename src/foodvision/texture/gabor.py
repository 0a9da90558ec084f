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

Reference: R. Porter, N. Canagarajah, "Robust rotation-invariant texture
classification: wavelet, Gabor filter and GMRF based schemes", IEE Proc.
Vision, Image and Signal Processing 144(3), 180-188, 1997; A. K. Jain, F. Farrokhnia, "Unsupervised texture
segmentation using Gabor filters", Pattern Recognition 24(12), 1167-1186, 1991,
doi:10.1016/0031-3203(91)90143-S.
"""

from __future__ import annotations

import math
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


@lru_cache(maxsize=128)
def _spectrum(shape: tuple[int, int], label_index: int) -> np.ndarray:
    """FFT of the kernel centred at (0, 0) (wrapped) on an FFT grid of ``shape``, divided by its size.

    complex64, so that a product with the image spectrum goes straight to an
    unscaled inverse DFT.
    """
    k = gabor_kernel(GABOR_FREQUENCIES[label_index])
    r = (k.shape[0] - 1) // 2
    grid = np.zeros(shape, dtype=np.complex128)
    grid[np.ix_(np.arange(-r, r + 1) % shape[0], np.arange(-r, r + 1) % shape[1])] = k
    spec = (sfft.fft2(grid) / (shape[0] * shape[1])).astype(np.complex64)
    spec.setflags(write=False)
    return spec


#: DFT sizes of the FFT grid (measured fast in OpenCV); a fragment uses the smallest >= its size +
#: the kernel radius along each axis, so only a few filter spectra are ever computed.  At most 128
#: are cached (complex64: 0.3 MB each at 192 x 192, i.e. < 40 MB for fragments up to ~150 px).
_LADDER: tuple[int, ...] = (16, 24, 32, 40, 48, 64, 72, 80, 96, 112, 128, 144, 160, 192, 240, 256, 288, 320,
                            384, 480, 512)


def _fast_len(n: int) -> int:
    for p in _LADDER:
        if p >= n:
            return p
    return cv2.getOptimalDFTSize(n)


def _fft_shape(h: int, w: int, radius: int) -> tuple[int, int]:
    """DFT grid with no wrap-around into the h x w block (>= h + R by >= w + R), sizes from _LADDER."""
    return _fast_len(h + radius), _fast_len(w + radius)


_RADII = tuple(_radius(f) for f in GABOR_FREQUENCIES)


def _plan(want: frozenset[str]) -> tuple[tuple[int, ...], int] | None:
    """(indices of the frequencies asked for, the largest kernel radius among them), or None."""
    which = tuple(i for i, k in enumerate(GABOR_LABELS)
                  if f"gabor_mean_f{k}" in want or f"gabor_std_f{k}" in want)
    return (which, max(_RADII[i] for i in which)) if which else None


def _values(frag: Fragment, plan: tuple[tuple[int, ...], int]) -> np.ndarray:
    """The 8 values (mean, std per frequency; frequencies not in ``plan`` give 0s)."""
    which, radius = plan
    h, w = frag.image.shape
    shape = _fft_shape(h, w, radius)
    x = np.empty(shape, dtype=np.float32)
    _kernels.fill_centered(frag.image, frag.mask, frag.use_mask, frag.grey_mean, x)
    # (P, Q, 2) float32 <-> (P, Q) complex64 views: no copies between OpenCV and numpy
    spec_img = cv2.dft(x, flags=cv2.DFT_COMPLEX_OUTPUT, nonzeroRows=h).view(np.complex64)[..., 0]
    mask8 = frag.mask.view(np.uint8) if frag.use_mask else np.ones((h, w), dtype=np.uint8)
    row_len = 2 * shape[1]
    out = np.zeros(8)
    for i in which:
        prod = spec_img * _spectrum(shape, i)
        z = cv2.idft(prod.view(np.float32).reshape(shape[0], shape[1], 2), flags=cv2.DFT_COMPLEX_OUTPUT)
        out[2 * i], out[2 * i + 1] = _kernels.gabor_moments(z.reshape(-1), row_len, mask8)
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
