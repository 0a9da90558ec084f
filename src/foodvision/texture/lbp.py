"""Rotation-invariant uniform LBP (riu2, 8 neighbours, radius 1) and VAR centiles (section 5.3.1).

Definitions (docs/spec-notes.md "Texture features"):

* The 8 neighbours of a pixel are the pixels of its 3 x 3 square (no
  interpolation: this is *not* scikit-image's ``local_binary_pattern``, which
  samples a circle of radius 1 and interpolates the diagonal neighbours; see
  docs/texture.md for the comparison).
* A neighbour's bit is 1 when its grey value is >= the centre's.
* Only *interior* pixels count: off the image border, whole 3 x 3
  neighbourhood in the foreground.
* riu2: a pattern with at most 2 circular 0/1 transitions is uniform and is
  labelled by its number of 1 bits (0..8); all others are labelled 9.  The 10
  features ``lbp_0 .. lbp_9`` are the normalised histogram of these labels.
* VAR (eq. 5.2) is the population variance of the 8 neighbours (the centre
  excluded).  Its 11 centiles ``var_c01 .. var_c11`` are the cut values where
  the normalised cumulative histogram of all interior VAR values first reaches
  k/12: with the n values sorted, ``v[ceil(k n / 12) - 1]`` (the "inverted CDF"
  quantile), in grey levels squared.

Reference: T. Ojala, M. Pietikainen, T. Maenpaa, "Multiresolution gray-scale
and rotation invariant texture classification with local binary patterns",
IEEE TPAMI 24(7), 971-987, 2002, doi:10.1109/TPAMI.2002.1017623.
"""

from __future__ import annotations

import numpy as np

from foodvision._validation import check_image_uint8
from foodvision.texture import _kernels
from foodvision.texture._fragment import Fragment, check_mask, prepare

__all__ = ["lbp_var_features", "riu2_labels"]


def _values(frag: Fragment, plan: tuple[bool, bool]) -> np.ndarray:
    """The 21 values (entries not asked for by ``plan`` are 0); the kernel :func:`extract` runs."""
    do_lbp, do_var = plan
    return frag.core_slice(_kernels.O_LBP, 21, lbp=do_lbp, var=do_var)


def lbp_var_features(image, mask=None) -> np.ndarray:
    """The 21 LBP/VAR features: riu2 histogram (10) and VAR centiles (11).

    Parameters
    ----------
    image : (H, W) uint8 ndarray
        Grey image.
    mask : (H, W) bool ndarray, optional
        Foreground; None means the whole image.

    Returns
    -------
    features : (21,) float64 ndarray
        ``lbp_0 .. lbp_9`` (fractions of the interior pixels, summing to 1), then
        ``var_c01 .. var_c11`` (grey levels squared), in the order of
        ``FEATURE_FAMILIES["lbp_var"]``.

    Notes
    -----
    See the module docstring for every definition choice.  Reference: Ojala et
    al. 2002, doi:10.1109/TPAMI.2002.1017623.
    """
    return _values(prepare(image, mask), (True, True))


def riu2_labels(image, mask=None) -> np.ndarray:
    """Per-pixel riu2 label (0..9) of the 3 x 3 LBP; -1 where the pixel is not interior.

    Parameters
    ----------
    image : (H, W) uint8 ndarray
    mask : (H, W) bool ndarray, optional

    Returns
    -------
    labels : (H, W) int8 ndarray
        For display and for comparison with ``skimage.feature.local_binary_pattern``.
    """
    img = check_image_uint8(image).astype(np.int16)
    m = np.ones(img.shape, dtype=bool) if mask is None else check_mask(mask, img.shape)
    h, w = img.shape
    out = np.full((h, w), -1, dtype=np.int8)
    if h < 3 or w < 3:
        return out
    c = img[1:-1, 1:-1]
    ring = [(-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1)]
    code = np.zeros(c.shape, dtype=np.int32)
    inside = m[1:-1, 1:-1].copy()
    for bit, (dr, dc) in enumerate(ring):
        code |= (img[1 + dr:h - 1 + dr, 1 + dc:w - 1 + dc] >= c).astype(np.int32) << bit
        inside &= m[1 + dr:h - 1 + dr, 1 + dc:w - 1 + dc]
    out[1:-1, 1:-1] = np.where(inside, _kernels.RIU2_TABLE[code], -1)
    return out
