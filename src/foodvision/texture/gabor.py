"""Circularly symmetric Gabor filters (section 5.3.2; Porter and Canagarajah 1997).

Definitions (docs/spec-notes.md "Texture features"):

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
* Features (eq. 5.10 with means, docs/spec-notes.md): the mean and the population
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

import numpy as np
import scipy.fft as sfft

from foodvision._validation import check_image_uint8, check_positive
from foodvision.texture._fragment import Fragment, check_mask, prepare
from foodvision.texture._gabor_fft import F_SIGMA, N_STDS, moments_into, sampled_kernel
from foodvision.texture._names import FEATURE_FAMILIES, GABOR_FREQUENCIES
from foodvision.texture._plan import plan_gabor

__all__ = ["gabor_kernel", "gabor_features", "gabor_magnitude", "F_SIGMA", "N_STDS"]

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
    return sampled_kernel(check_positive(frequency, "frequency"))


def _values(frag: Fragment, plan: tuple[int, ...]) -> np.ndarray:
    """The 8 values (mean, std per frequency; frequencies not in ``plan`` give 0s)."""
    out = np.zeros(8)
    moments_into(frag.image, frag.mask, frag.use_mask, frag.grey_mean, frag.n_foreground, plan, out)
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
    return _values(prepare(image, mask), plan_gabor(frozenset(FEATURE_FAMILIES["gabor"])))
