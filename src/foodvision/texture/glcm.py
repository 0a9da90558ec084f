"""Circularly symmetric grey-level co-occurrence matrices, CS-GLCM (section 5.3.4, appendix A).

Definitions (docs/spec-notes.md "Texture features"):

* Grey levels are quantised to 16: ``q = grey // 16``.
* For r = 1, 2 the matrix counts every *ordered* pair (p, s) of foreground
  pixels at chessboard distance ``max(|dr|, |dc|) == r`` (the 8- and 16-pixel
  rings of fig. 5.7b); it is therefore symmetric.  It is 16 x 16 (the "8 x 8" of
  appendix A is a typo) and normalised to sum 1.
* Entropy ``-sum C log2 C`` (bits, 0 log 0 = 0); energy ``sum C^2``; contrast
  ``sum (i - j)^2 C``; homogeneity ``sum C / (1 + |i - j|)``; correlation
  ``sum (i - mu)(j - mu) C / sigma^2`` with mu and the *population* standard
  deviation sigma of q over all foreground pixels (not the pair marginals).
  A constant fragment (sigma = 0) has correlation 1 by convention.

Reference: R. M. Haralick, K. Shanmugam, I. Dinstein, "Textural features for
image classification", IEEE Trans. SMC 3(6), 610-621, 1973,
doi:10.1109/TSMC.1973.4309314; M. Petrou, P. G. Sevilla, "Image Processing:
Dealing with Texture", Wiley 2006.
"""

from __future__ import annotations

import numpy as np

from foodvision.texture import _kernels
from foodvision.texture._fragment import Fragment, prepare

__all__ = ["cs_glcm", "cs_glcm_features", "HALF_RINGS"]


def _half_ring(r: int) -> np.ndarray:
    """Offsets (dr, dc) at chessboard distance r, one of each opposite pair."""
    ring = [(dr, dc) for dr in range(-r, r + 1) for dc in range(-r, r + 1) if max(abs(dr), abs(dc)) == r]
    half = [(dr, dc) for dr, dc in ring if dr > 0 or (dr == 0 and dc > 0)]
    return np.array(half, dtype=np.int64)


#: r -> the half ring of offsets (dr, dc) counted by the kernel (4 for r=1, 8 for r=2).
HALF_RINGS: dict[int, np.ndarray] = {1: _half_ring(1), 2: _half_ring(2)}
_PROPS = ("entropy", "energy", "contrast", "homogeneity", "correlation")


def _matrices(frag: Fragment, radii: list[int]) -> dict[int, np.ndarray]:
    c1, c2 = _kernels.glcm_counts(frag.image, frag.mask, frag.use_mask, 1 in radii, 2 in radii)
    out = {}
    for r, half in ((1, c1), (2, c2)):
        if r in radii:
            full = half + half.T
            out[r] = full / float(full.sum())
    return out


def _values(frag: Fragment, plan: tuple[bool, bool]) -> np.ndarray:
    """The 10 values (a radius not asked for by ``plan`` gives 0s); the kernel :func:`extract` runs."""
    do1, do2 = plan
    return frag.core_slice(_kernels.O_GLCM, 10, glcm_r1=do1, glcm_r2=do2)


def cs_glcm(image, mask=None, r: int = 1) -> np.ndarray:
    """The normalised 16 x 16 circularly symmetric co-occurrence matrix at chessboard distance ``r``.

    Parameters
    ----------
    image : (H, W) uint8 ndarray
    mask : (H, W) bool ndarray, optional
        Foreground (None: whole image).
    r : {1, 2}
        Chessboard distance of the pairs.

    Returns
    -------
    C : (16, 16) float64 ndarray
        Symmetric, sums to 1; ``C[i, j]`` is the fraction of ordered foreground
        pairs with levels (i, j).
    """
    if r not in HALF_RINGS:
        raise ValueError(f"r must be 1 or 2 (the rings of fig. 5.7b), got {r!r}")
    frag = prepare(image, mask)
    return _matrices(frag, [r])[r]


def cs_glcm_features(image, mask=None) -> np.ndarray:
    """The 10 CS-GLCM features: entropy, energy, contrast, homogeneity, correlation for r = 1, then r = 2.

    Parameters
    ----------
    image : (H, W) uint8 ndarray
    mask : (H, W) bool ndarray, optional

    Returns
    -------
    features : (10,) float64 ndarray
        In the order of ``FEATURE_FAMILIES["cs_glcm"]``; entropy in bits,
        contrast in (grey levels / 16)^2.

    Notes
    -----
    Definitions in the module docstring; Haralick et al. 1973,
    doi:10.1109/TSMC.1973.4309314.
    """
    return _values(prepare(image, mask), (True, True))
