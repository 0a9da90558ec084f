"""Grey-histogram statistics (section 5.3.5, appendix B).

Definitions (docs/spec-notes.md "Texture features"):

* 7 equal-width bins over the 8-bit range [0, 256): grey g falls in bin
  ``k = floor(7 g / 256)`` (0-based; the edges are 256 k / 7, so bins hold 37, 37,
  36, 37, 36, 37, 36 grey values).  ``hist_bin_1 .. hist_bin_7`` are the fractions of the
  foreground pixels in each bin.
* The bin value ``Val_k`` is the bin's centre in grey levels,
  ``(k + 1/2) 256 / 7 - 1/2`` (k 0-based; grey g stands for [g - 1/2, g + 1/2)).
* mean = sum Val_k NH_k (appendix B.1's 1/N is a typo), variance =
  sum (Val_k - mean)^2 NH_k, entropy = -sum NH_k log2 NH_k (bits, 0 log 0 = 0),
  energy = sum NH_k^2, skewness = sum (Val_k - mean)^3 NH_k / var^1.5, kurtosis =
  sum (Val_k - mean)^4 NH_k / var^2 - 3 (excess).  When all foreground pixels
  fall in one bin (variance 0) skewness and kurtosis are 0 by convention.

Reference: R. L. Ott, M. Longnecker, "An Introduction to Statistical Methods
and Data Analysis", 5th ed., Duxbury 2001.
"""

from __future__ import annotations

import numpy as np

from foodvision.texture import _kernels
from foodvision.texture._fragment import Fragment, prepare

__all__ = ["histogram_features", "BIN_EDGES", "BIN_VALUES"]

#: Bin edges in grey levels (continuous; bin k holds the integers g with BIN_EDGES[k] <= g < BIN_EDGES[k+1]).
BIN_EDGES: np.ndarray = 256.0 * np.arange(8) / 7.0
#: Val_k: the centre of each bin in grey levels.
BIN_VALUES: np.ndarray = _kernels.BIN_VALUES


def _values(frag: Fragment, plan: bool = True) -> np.ndarray:
    return _kernels.hist_stats(frag.hist256, _kernels.BIN_OF_GREY, _kernels.BIN_VALUES)


def histogram_features(image, mask=None) -> np.ndarray:
    """The 13 histogram features: 7 normalised bins, mean, variance, entropy, energy, skewness, kurtosis.

    Parameters
    ----------
    image : (H, W) uint8 ndarray
    mask : (H, W) bool ndarray, optional

    Returns
    -------
    features : (13,) float64 ndarray
        In the order of ``FEATURE_FAMILIES["histogram"]``; mean in grey levels,
        variance in grey levels squared, entropy in bits.
    """
    return _values(prepare(image, mask))
