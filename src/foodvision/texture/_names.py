"""The 56 feature names of section 5.3, their order and their families.

The order is the contract other subsystems rely on (walnut protocol, sorter):
never reorder, only append.
"""

from __future__ import annotations

import math

__all__ = ["FEATURE_NAMES", "FEATURE_FAMILIES", "GABOR_FREQUENCIES", "GABOR_LABELS"]

#: Centre frequencies of the circular Gabor filters, cycles/pixel (section 5.3.2):
#: F = sqrt(2) * {1/4, 1/8, 1/16, 1/32}; label ``fK`` stands for sqrt(2)/K.
GABOR_LABELS: tuple[int, ...] = (4, 8, 16, 32)
GABOR_FREQUENCIES: tuple[float, ...] = tuple(math.sqrt(2.0) / k for k in GABOR_LABELS)

_LBP = tuple(f"lbp_{k}" for k in range(10))
_VAR = tuple(f"var_c{k:02d}" for k in range(1, 12))
_GABOR = tuple(name for k in GABOR_LABELS for name in (f"gabor_mean_f{k}", f"gabor_std_f{k}"))
_WAVELET = ("wavelet_L3", "wavelet_H1", "wavelet_H2", "wavelet_H3")
_GLCM_PROPS = ("entropy", "energy", "contrast", "homogeneity", "correlation")
_GLCM = tuple(f"glcm_{p}_r{r}" for r in (1, 2) for p in _GLCM_PROPS)
_HIST = tuple(f"hist_bin_{k}" for k in range(1, 8)) + (
    "hist_mean", "hist_variance", "hist_entropy", "hist_energy", "hist_skewness", "hist_kurtosis")

#: The 56 feature names, in the order of :func:`foodvision.texture.extract`'s output.
FEATURE_NAMES: tuple[str, ...] = _LBP + _VAR + _GABOR + _WAVELET + _GLCM + _HIST

#: Family name -> the names of its features (in FEATURE_NAMES order).
FEATURE_FAMILIES: dict[str, tuple[str, ...]] = {
    "lbp_var": _LBP + _VAR,
    "gabor": _GABOR,
    "wavelet": _WAVELET,
    "cs_glcm": _GLCM,
    "histogram": _HIST,
}

assert len(FEATURE_NAMES) == 56 and len(set(FEATURE_NAMES)) == 56
