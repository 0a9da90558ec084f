"""Rotation-invariant texture features of section 5.3.

Fifty-six features in five families, computed on the foreground of a grey
fragment image:

============  =====  ==========================================================
family        count  names
============  =====  ==========================================================
lbp_var       21     ``lbp_0..lbp_9`` (riu2 histogram), ``var_c01..var_c11``
gabor         8      ``gabor_mean_fK``, ``gabor_std_fK``, K = 4, 8, 16, 32
wavelet       4      ``wavelet_L3``, ``wavelet_H1..H3``
cs_glcm       10     5 statistics of the r = 1 and r = 2 CS-GLCM
histogram     13     ``hist_bin_1..7`` and 6 statistics
============  =====  ==========================================================

Use :func:`extract` for one fragment, :func:`extract_batch` for many;
:func:`resolve_features` checks a subset once (a :class:`FeatureRequest`).  The
definitions are in the family modules' docstrings and in docs/texture.md.
"""

from foodvision.texture._core import extract, extract_batch
from foodvision.texture._names import FEATURE_FAMILIES, FEATURE_NAMES, GABOR_FREQUENCIES
from foodvision.texture.request import FeatureRequest, resolve_features

__all__ = ["extract", "extract_batch", "resolve_features", "FeatureRequest", "FEATURE_NAMES", "FEATURE_FAMILIES",
           "GABOR_FREQUENCIES"]
