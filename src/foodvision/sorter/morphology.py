"""Shape operations of the sorter on object masks: hole filling, solidity, the split of touching fragments.

References
----------
Beucher, S. and Meyer, F. (1993).  The morphological approach to segmentation:
the watershed transformation.  In: Mathematical Morphology in Image
Processing, 433-481 (the split of touching fragments).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["fill_holes", "solidity", "fill_holes_solidity", "split_touching"]


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill the holes of a boolean mask (background not 4-connected to the border), like
    ``scipy.ndimage.binary_fill_holes`` but with one OpenCV flood fill.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    pad = cv2.copyMakeBorder(m, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    ff = np.zeros((pad.shape[0] + 2, pad.shape[1] + 2), np.uint8)
    cv2.floodFill(pad, ff, (0, 0), 2, flags=4)
    return (pad[1:-1, 1:-1] != 2)


def solidity(mask: np.ndarray) -> float:
    """Area of a mask over the area of its convex hull (1.0 for an empty mask or a degenerate hull).

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)

    Returns
    -------
    float
        Pixel count over the area of the hull polygon (drawn through the
        boundary pixels' centres), so about 1 for a convex mask (a little above
        for small ones) and lower for touching fragments.
    """
    cnts, _ = cv2.findContours(mask.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not cnts:
        return 1.0
    hull = cv2.convexHull(np.concatenate(cnts))
    ha = cv2.contourArea(hull)
    return float(mask.sum()) / ha if ha > 0 else 1.0


def fill_holes_solidity(mask: np.ndarray) -> tuple[np.ndarray, float]:
    """:func:`fill_holes` and the :func:`solidity` of the filled mask in one compiled pass.

    The same results as ``m = fill_holes(mask); solidity(m)`` (the hull of the
    pixel centres is the hull of each row's first and last pixel; its area is
    exact for integer coordinates), about 3 times faster on fragment crops: no
    padded copy, and only the background between a row's first and last
    pixel is flood-filled.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)

    Returns
    -------
    filled : ndarray of bool, shape (H, W)
    solidity : float
        Filled pixel count over the hull area (1.0 for an empty mask or a degenerate hull).
    """
    from foodvision.sorter import _kernels

    m = np.asarray(mask)
    if m.dtype != np.bool_ or m.ndim != 2:
        raise TypeError(f"mask must be a 2-D boolean array, got {m.dtype} of shape {m.shape}; "
                        "convert with mask > 0")
    m = np.ascontiguousarray(m)
    filled = np.empty(m.shape, np.bool_)
    area, hull = _kernels.fill_holes_solidity(m.view(np.uint8), filled)
    return filled, (float(area) / hull if hull > 0 else 1.0)


def split_touching(mask: np.ndarray, min_distance_px: float) -> np.ndarray:
    """Split a mask of touching fragments by a watershed of its distance transform.

    Markers are the maxima of the distance transform within ``min_distance_px``
    (grey dilation with a square of that half-width) that are at least half as
    deep as the deepest; the parts are the watershed basins of the inverted
    distance transform from those markers, inside the mask
    (:func:`skimage.segmentation.watershed`).

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    min_distance_px : float
        Minimum distance between fragment centres, pixels.

    Returns
    -------
    labels : ndarray of int32, shape (H, W)
        0 outside, 1..n the parts (n = 1 when no split was found).
    """
    m8 = np.ascontiguousarray(mask, dtype=np.uint8)
    dist = cv2.distanceTransform(m8, cv2.DIST_L2, 5)
    size = max(3, int(2 * min_distance_px) | 1)
    dil = cv2.dilate(dist, np.ones((size, size), np.uint8))
    peaks = ((dist >= dil) & (dist >= 0.5 * float(dist.max())) & mask).astype(np.uint8)
    n, markers = cv2.connectedComponents(peaks, connectivity=8, ltype=cv2.CV_32S)
    if n <= 2:
        return mask.astype(np.int32)
    from skimage.segmentation import watershed

    return watershed(-dist, markers, mask=mask).astype(np.int32)
