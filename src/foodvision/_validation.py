"""Shared input validation: every public function checks its input with these,
so that an error names the parameter, says what was expected and what came, and
how to fix it."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["as_float_array", "check_finite", "check_positive", "check_image_uint8", "check_same_length"]


def as_float_array(value: Any, name: str, *, shape: tuple[int | None, ...] | None = None,
                   ndim: int | None = None, finite: bool = True) -> np.ndarray:
    """Convert ``value`` to a float64 array and check its shape.

    ``shape`` may contain ``None`` for a free axis, e.g. ``(None, 3)``.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be numeric array-like, got {type(value).__name__}: {exc}") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got an array of shape {arr.shape}")
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
        if not ok:
            want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if finite:
        check_finite(arr, name)
    return arr


def check_finite(arr: np.ndarray, name: str) -> None:
    """Raise ``ValueError`` naming ``name`` and the first bad index if ``arr`` has NaN or inf."""
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} contains {int(bad.sum())} non-finite value(s) (NaN or inf), first at index {idx}; "
                         "remove or fill them before calling")


def check_positive(value: Any, name: str, *, strict: bool = True) -> float:
    """Return ``float(value)`` after checking it is a finite (strictly) positive number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or (v <= 0 if strict else v < 0):
        raise ValueError(f"{name} must be {'> 0' if strict else '>= 0'} and finite, got {value!r}")
    return v


def check_image_uint8(image: Any, name: str = "image") -> np.ndarray:
    """Check ``image`` is a 2-D uint8 array and return it (C-contiguous)."""
    arr = np.asarray(image)
    if arr.ndim != 2:
        hint = " (for an RGB image use skimage.color.rgb2gray then skimage.util.img_as_ubyte)" if arr.ndim == 3 else ""
        raise ValueError(f"{name} must be a 2-D grey image, got an array of shape {arr.shape}{hint}")
    if arr.dtype != np.uint8:
        raise TypeError(f"{name} must have dtype uint8, got {arr.dtype}; convert with skimage.util.img_as_ubyte(image) "
                        "(floats in [0, 1]) or np.clip(image, 0, 255).astype(np.uint8) (0..255 values)")
    return np.ascontiguousarray(arr)


def check_same_length(**arrays: np.ndarray) -> int:
    """Check all arrays have the same first dimension; return it."""
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"{k} has {n}" for k, n in lengths.items())
        raise ValueError(f"mismatched array lengths: {desc}; they must describe the same points")
    return next(iter(lengths.values())) if lengths else 0
