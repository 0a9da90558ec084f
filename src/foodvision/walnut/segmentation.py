"""Foreground segmentation of backlit fragments against the bright film.

On a backlit image every fragment is darker than the film around it (even the
most translucent light meat transmits well under the bare film's level), so a
global threshold between the two grey populations separates them.  The
threshold is Otsu's (Otsu 1979), computed on a lightly smoothed image, and
capped at ``max_rel`` (default 0.9) of the film's level so that a frame with
very little film, or a fragment-free frame, does not split the film's own
noise; the film's level is the 95th percentile of the image.  The binary map is
cleaned by a morphological opening (3 x 3, removes isolated noise pixels),
holes are filled (bright translucent spots inside a fragment belong to it), and
connected components smaller than ``min_area_px`` are dropped.  Components are
8-connected.

References
----------
Otsu, N. (1979). A threshold selection method from gray-level histograms. IEEE
Trans. Systems, Man, and Cybernetics 9(1), 62-66, doi:10.1109/TSMC.1979.4310076.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from scipy import ndimage as ndi

from foodvision._validation import check_image_uint8

__all__ = ["foreground_threshold", "segment_foreground", "segment_fragments", "segment_largest"]


def _check_params(min_area_px: Any, max_rel: Any) -> tuple[int, float]:
    if int(min_area_px) != min_area_px or min_area_px < 1:
        raise ValueError(f"min_area_px must be an integer >= 1, got {min_area_px!r}")
    if not 0.0 < float(max_rel) <= 1.0:
        raise ValueError(f"max_rel must be in (0, 1], got {max_rel!r}")
    return int(min_area_px), float(max_rel)


def foreground_threshold(image: np.ndarray, *, max_rel: float = 0.9) -> float:
    """Grey level below which a pixel is foreground.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W)
        Backlit image (bright film, darker fragments).
    max_rel : float
        Cap of the threshold relative to the film level (95th percentile).

    Returns
    -------
    float
        ``min(otsu(smoothed), max_rel * film_level)``.

    References
    ----------
    Otsu (1979), doi:10.1109/TSMC.1979.4310076.
    """
    image = check_image_uint8(image, "image")
    _, max_rel = _check_params(1, max_rel)
    sm = cv2.GaussianBlur(image, (3, 3), 0)
    otsu, _ = cv2.threshold(sm, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    film = float(np.percentile(sm, 95))
    return float(min(otsu, max_rel * film))


def segment_foreground(image: np.ndarray, *, min_area_px: int = 20, max_rel: float = 0.9) -> np.ndarray:
    """Boolean foreground (all fragments) of a backlit image.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W)
    min_area_px : int
        Components smaller than this (pixels) are dropped (noise, dust).
    max_rel : float
        See :func:`foreground_threshold`.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    labels, _ = segment_fragments(image, min_area_px=min_area_px, max_rel=max_rel)
    return labels > 0


def segment_fragments(image: np.ndarray, *, min_area_px: int = 20, max_rel: float = 0.9) -> tuple[np.ndarray, int]:
    """Label every fragment of a backlit image.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W)
    min_area_px : int
        Minimum component area in pixels.
    max_rel : float
        See :func:`foreground_threshold`.

    Returns
    -------
    labels : ndarray of int32, shape (H, W)
        0 = film, 1..n = fragments, numbered by decreasing area.
    n : int
        Number of fragments.
    """
    image = check_image_uint8(image, "image")
    min_area_px, max_rel = _check_params(min_area_px, max_rel)
    thr = foreground_threshold(image, max_rel=max_rel)
    sm = cv2.GaussianBlur(image, (3, 3), 0)
    fg = (sm < thr).astype(np.uint8)
    fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    fg = ndi.binary_fill_holes(fg).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.flatnonzero(areas >= min_area_px)
    keep = keep[np.argsort(-areas[keep], kind="stable")]
    remap = np.zeros(n, dtype=np.int32)
    remap[keep + 1] = np.arange(1, keep.size + 1, dtype=np.int32)
    return remap[lab], int(keep.size)


def segment_largest(image: np.ndarray, *, min_area_px: int = 20, max_rel: float = 0.9) -> np.ndarray:
    """Mask of the largest fragment of a one-fragment image.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W)
    min_area_px, max_rel
        See :func:`segment_fragments`.

    Returns
    -------
    ndarray of bool, shape (H, W)

    Raises
    ------
    ValueError
        If no fragment of at least ``min_area_px`` pixels is found.
    """
    labels, n = segment_fragments(image, min_area_px=min_area_px, max_rel=max_rel)
    if n == 0:
        raise ValueError(f"no fragment of at least {min_area_px} pixels darker than the film was found in image "
                         f"(grey range {int(np.min(image))}-{int(np.max(image))}); is it a backlit image?")
    return labels == 1
