"""A simple foreground mask for whole-fragment images: Otsu's threshold.

For ``foodvision texture features --mask-from-background``.  (The walnut
subsystem has its own segmentation; this one is deliberately minimal.)

Rule: threshold the image at Otsu's level; of the two classes, the one that
holds the majority of the image's border pixels is the background (so it works
for a dark fragment on a bright backlight and for the reverse); the foreground
is the largest 8-connected component of the other class, with its holes filled.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi
from skimage.filters import threshold_otsu

from foodvision._validation import check_image_uint8

__all__ = ["otsu_foreground"]


def otsu_foreground(image) -> np.ndarray:
    """Foreground mask of a single fragment on a uniform background.

    Parameters
    ----------
    image : (H, W) uint8 ndarray

    Returns
    -------
    mask : (H, W) bool ndarray
        The largest 8-connected component of the non-background Otsu class,
        holes filled.  All False if the image is constant.

    References
    ----------
    N. Otsu, "A threshold selection method from gray-level histograms", IEEE
    Trans. SMC 9(1), 62-66, 1979, doi:10.1109/TSMC.1979.4310076.
    """
    img = check_image_uint8(image)
    if img.min() == img.max():
        return np.zeros(img.shape, dtype=bool)
    t = threshold_otsu(img)
    bright = img > t
    border = np.concatenate([bright[0], bright[-1], bright[1:-1, 0], bright[1:-1, -1]])
    fg = ~bright if border.mean() > 0.5 else bright
    labels, n = ndi.label(fg, structure=np.ones((3, 3), bool))
    if n == 0:
        return np.zeros(img.shape, dtype=bool)
    sizes = np.bincount(labels.ravel())[1:]
    return ndi.binary_fill_holes(labels == 1 + int(np.argmax(sizes)))
