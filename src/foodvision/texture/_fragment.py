"""Input validation and the per-fragment preparation shared by all families."""

from __future__ import annotations

from typing import Any

import numpy as np

from foodvision._validation import check_image_uint8
from foodvision.texture import _kernels

__all__ = ["Fragment", "prepare", "check_mask"]


class Fragment:
    """A validated fragment: the image cropped to the bounding box of its foreground.

    Cropping is exact for every family: the LBP/VAR interior, the co-occurrence
    pairs and the histogram only see foreground pixels, and the Gabor and
    wavelet families treat everything outside the foreground (inside or outside
    the image) as a uniform background at the foreground mean.
    """

    __slots__ = ("image", "mask", "use_mask", "_hist", "_mean", "_n")

    def __init__(self, image: np.ndarray, mask: np.ndarray, use_mask: bool) -> None:
        self.image = image
        self.mask = mask
        self.use_mask = use_mask
        self._hist: np.ndarray | None = None
        self._mean: float | None = None
        self._n: int = 0

    def core_slice(self, start: int, length: int, *, lbp: bool = False, var: bool = False,
                   wavelet: bool = False, glcm_r1: bool = False, glcm_r2: bool = False) -> np.ndarray:
        """Run the fused non-Gabor kernel for the families asked for; return ``out[start:start + length]``.

        Entries of the 56-vector that were not asked for stay 0.  This is the
        path of the per-family public functions; :func:`foodvision.texture.extract`
        calls ``_kernels.core_features_by_family`` once for all the families asked for.
        """
        out = np.zeros(56)
        _kernels.core_features_by_family(self.image, self.mask, self.use_mask, lbp, var, wavelet, glcm_r1, glcm_r2,
                                         False, out)
        return out[start:start + length]

    @property
    def hist256(self) -> np.ndarray:
        """256-bin histogram (counts) of the foreground grey values."""
        if self._hist is None:
            self._hist = _kernels.fg_histogram(self.image, self.mask, self.use_mask)
        return self._hist

    @property
    def n_foreground(self) -> int:
        if self._mean is None:
            self._n, self._mean = _kernels.hist_mean(self.hist256)
        return int(self._n)

    @property
    def grey_mean(self) -> float:
        """Mean grey value (0..255) of the foreground (the same arithmetic as ``_kernels.core_features``
        and ``core_features_by_family``)."""
        if self._mean is None:
            self._n, self._mean = _kernels.hist_mean(self.hist256)
        return float(self._mean)


def check_mask(mask: Any, shape: tuple[int, ...], name: str = "mask") -> np.ndarray:
    """Check ``mask`` is a boolean array of ``shape`` and return it (C-contiguous)."""
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        raise TypeError(f"{name} must be a boolean array (True = foreground), got dtype {m.dtype}; "
                        f"convert with {name} > 0 (e.g. for a 0/255 uint8 mask)")
    if m.shape != tuple(shape):
        raise ValueError(f"{name} must have the shape of image {tuple(shape)}, got {m.shape}; "
                         "pass the foreground mask of this very image (or None for the whole image)")
    return np.ascontiguousarray(m)


def prepare(image: Any, mask: Any = None, *, image_name: str = "image", mask_name: str = "mask") -> Fragment:
    """Validate ``image`` (2-D uint8) and ``mask`` (bool, same shape, or None) and crop to the foreground.

    Raises
    ------
    ValueError
        If the image is not 2-D, the mask has another shape, or the foreground
        has no interior pixel (one whose whole 3 x 3 neighbourhood is
        foreground and off the image border; LBP and VAR need at least one).
    TypeError
        If the image is not uint8 or the mask not boolean.
    """
    img = check_image_uint8(image, image_name)
    if mask is None:
        h, w = img.shape
        if h < 3 or w < 3:
            raise ValueError(f"{image_name} must be at least 3 x 3 pixels so that a pixel has a 3 x 3 "
                             f"neighbourhood inside it, got shape {img.shape}")
        return Fragment(img, np.ones((1, 1), dtype=np.bool_), False)
    m = check_mask(mask, img.shape, mask_name)
    r0, r1, c0, c1 = _kernels.mask_bbox(m)
    if r0 < 0:
        raise ValueError(f"{mask_name} has no foreground pixel (all False); pass mask=None for the whole "
                         "image or check the segmentation")
    if r0 or c0 or r1 < m.shape[0] or c1 < m.shape[1]:
        img = np.ascontiguousarray(img[r0:r1, c0:c1])
        m = np.ascontiguousarray(m[r0:r1, c0:c1])
    if not _kernels.has_interior(m):
        raise ValueError(f"the foreground of {mask_name} has no interior pixel (none has its whole 3 x 3 "
                         f"neighbourhood in the foreground; {int(m.sum())} foreground pixel(s)); the fragment is "
                         "too small or too thin for texture features: skip it or dilate the mask")
    return Fragment(img, m, True)
