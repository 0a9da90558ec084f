"""Sub-pixel laser-stripe detection per CCD column.

The stripe crosses every CCD column once (the laser sheet is a plane seen
obliquely); per column the brightest pixel gives the integer peak and a
three-point estimator the sub-pixel offset:

* ``"gaussian"`` (default): fit a parabola to the log of the three samples
  around the maximum -- exact for a Gaussian profile (Naidu & Fisher 1991,
  "A comparative analysis of algorithms for determining the peak position of
  a stripe to sub-pixel accuracy", BMVC 1991, pp. 217-226, found it the most
  accurate of the simple estimators);
* ``"parabola"``: parabola through the three samples;
* ``"cog"``: centre of gravity of the samples above
  ``background + threshold (peak - background)`` (what smart cameras compute
  on the sensor).

Input can be full frames (rows x cols, a row band searched per column) or the
per-column windows a smart camera's region of interest holds (``window``
(T, cols, W) with ``row0`` the first row of each window).
"""

from __future__ import annotations

import numpy as np

from foodvision._validation import check_image_uint8
from foodvision.xray import _kernels as K

__all__ = ["METHODS", "detect_stripe", "detect_stripe_windows"]

METHODS = {"gaussian": 0, "parabola": 1, "cog": 2}


def _method(method: str) -> int:
    if method not in METHODS:
        raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    return METHODS[method]


def detect_stripe(image, *, method: str = "gaussian", row_range=None, min_peak: float = 20.0,
                  background: float = 0.0, threshold: float = 0.4, half: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel stripe row in every column of a CCD frame.

    Parameters
    ----------
    image : ndarray, shape (rows, cols), uint8
        CCD frame.
    method : {"gaussian", "parabola", "cog"}
        Sub-pixel estimator (module notes).
    row_range : (array_like, array_like) or None
        Per-column inclusive row band ``(row_lo, row_hi)`` to search (e.g. the
        rows that the LUTs map into the belt region); default the whole column.
    min_peak : float
        A column whose maximum is less than ``min_peak`` grey levels above
        ``background`` has no stripe (NaN).
    background : float
        Grey level behind the laser filter.
    threshold : float
        Fraction of the peak above background for ``"cog"``.
    half : int
        Half-height (rows) of the ``"cog"`` window around the maximum.

    Returns
    -------
    rows : ndarray, shape (cols,), float64
        Sub-pixel row (pixel centres at integers, ``docs/conventions.md``); NaN: none.
    peak : ndarray, shape (cols,), float64
        Grey level of the maximum (0 where none).

    References
    ----------
    Naidu, D. K. & Fisher, R. B. (1991), BMVC 1991, pp. 217-226.
    """
    img = check_image_uint8(image, "image")
    m = _method(method)
    H, W = img.shape
    if row_range is None:
        lo = np.zeros(W, np.int64)
        hi = np.full(W, H - 1, np.int64)
    else:
        lo = np.asarray(row_range[0], np.int64)
        hi = np.asarray(row_range[1], np.int64)
        if lo.shape != (W,) or hi.shape != (W,):
            raise ValueError(f"row_range must be two arrays of shape ({W},) (one per column), "
                             f"got {lo.shape}, {hi.shape}")
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold}")
    rows = np.empty(W)
    amp = np.empty(W)
    K.peaks_in_frame(img, lo, hi, m, float(min_peak), float(background), float(threshold), int(half), rows, amp)
    return rows, amp


def detect_stripe_windows(window, row0, *, method: str = "gaussian", min_peak: float = 20.0,
                          background: float = 0.0, threshold: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel stripe rows from per-column windows (a smart camera's region of interest).

    Parameters
    ----------
    window : ndarray, shape (T, cols, W), uint8
        W rows around the stripe for every column of T frames.
    row0 : ndarray, shape (T, cols), int
        First CCD row of each window (< 0: the column has no window).
    method, min_peak, background, threshold
        As :func:`detect_stripe`.

    Returns
    -------
    rows, peak : ndarray, shape (T, cols), float64
    """
    win = np.asarray(window)
    if win.ndim != 3 or win.dtype != np.uint8:
        raise ValueError(f"window must be a uint8 array of shape (T, cols, W), got {win.dtype} {win.shape}")
    r0 = np.asarray(row0)
    if r0.shape != win.shape[:2]:
        raise ValueError(f"row0 must have shape {win.shape[:2]} (T, cols), got {r0.shape}")
    if win.shape[2] < 3:
        raise ValueError(f"window must hold at least 3 rows per column, got {win.shape[2]}")
    m = _method(method)
    rows = np.empty(win.shape[:2])
    amp = np.empty(win.shape[:2])
    K.peaks_in_windows(np.ascontiguousarray(win), np.ascontiguousarray(r0.astype(np.int64)), m, float(min_peak),
                       float(background), float(threshold), rows, amp)
    return rows, amp
