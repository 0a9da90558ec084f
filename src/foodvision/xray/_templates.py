"""Matched-filter templates of the contaminant detector: sampled Gaussian blobs, isotropic and elongated.

Shared by the detector (:func:`foodvision.xray.detection.detect_contaminants`) and the roughness in
orientation of its elongated family (:func:`foodvision.xray.threshold.orientation_roughness`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["gaussian_template", "matched_filters"]


def gaussian_template(sa: float, sb: float, th: float, dtype=np.float32) -> np.ndarray:
    """Gaussian blob of sigmas ``(sa, sb)`` with its ``sa`` axis at angle ``th`` (rad) from the u axis, sum 1."""
    half = int(math.ceil(3.0 * max(sa, sb)))
    y, x = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
    a = x * math.cos(th) + y * math.sin(th)
    b = -x * math.sin(th) + y * math.cos(th)
    k = np.exp(-0.5 * (a / sa) ** 2 - 0.5 * (b / sb) ** 2)
    return (k / k.sum()).astype(dtype)


def matched_filters(smooth_sigma_px: float, n_orientations: int, along_px: float, across_px: float):
    """The isotropic matched filter and ``n_orientations`` elongated ones (for slivers), float32, sum 1."""
    return [(gaussian_template(sa, sb, th), (sa, sb)) for sa, sb, th in [(smooth_sigma_px, smooth_sigma_px, 0.0)] + [
            (along_px, across_px, math.pi * i / n_orientations) for i in range(n_orientations)]]
