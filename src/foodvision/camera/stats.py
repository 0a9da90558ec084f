"""Error statistics and parameter uncertainty shared by every camera report.

Tables 4.1-4.3 of the dissertation report MEAN, RMS, STD and MAX of the
distance between extracted and re-projected feature points, in pixels and in
millimetres (pixels times the camera's local resolution).  The uncertainty of
a least-squares estimate is the usual first-order covariance
``sigma^2 (J^T J)^-1`` with ``sigma^2 = SSR / (m - p)`` (Hartley and
Zisserman 2004, section 5.2; mrcal's "uncertainty" in the same spirit).
"""

from __future__ import annotations

import hashlib

import numpy as np

from foodvision._validation import as_float_array

__all__ = ["error_statistics", "flatten_errors", "covariance_from_jacobian", "find_outliers", "input_hash"]

_KEYS = ("mean", "rms", "std", "max")


def error_statistics(distances_px, mm_per_px=1.0) -> dict[str, dict[str, float]]:
    """MEAN, RMS, STD and MAX of point distances, in pixels and in mm.

    Parameters
    ----------
    distances_px : array_like, shape (N,)
        Non-negative distances between extracted and re-projected points, in
        pixels (for a 2-D camera the Euclidean distance, for the line-scan
        camera ``|u - u_hat|``).
    mm_per_px : float or array_like, shape (N,)
        Resolution converting each distance to mm: a scalar (e.g. the X-ray
        detector pitch, 0.4 mm) or one value per point (e.g.
        :meth:`TsaiCamera.mm_per_pixel_on_plane`).

    Returns
    -------
    dict
        ``{"px": {"mean", "rms", "std", "max", "n"}, "mm": {...}}``.  STD is the
        population standard deviation of the distances (so
        ``rms^2 = mean^2 + std^2``), as in tables 4.1-4.3.

    References
    ----------
    *Machine Vision Technology for Food Quality and Safety Inspections* (dissertation), section 4.6, tables 4.1-4.3.
    """
    d = as_float_array(distances_px, "distances_px", ndim=1)
    if d.size == 0:
        raise ValueError("distances_px must hold at least one distance, got an empty array")
    if (d < 0).any():
        raise ValueError(f"distances_px must be >= 0 (they are distances), got min {d.min():g}; pass np.abs or norms")
    s = np.asarray(mm_per_px, dtype=np.float64)
    if s.ndim not in (0, 1) or (s.ndim == 1 and s.shape[0] != d.shape[0]):
        raise ValueError(f"mm_per_px must be a scalar or have shape ({d.shape[0]},) like distances_px, got {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("mm_per_px must be finite and > 0 (the camera resolution in mm per pixel)")
    out = {}
    for unit, v in (("px", d), ("mm", d * s)):
        out[unit] = {"mean": float(v.mean()), "rms": float(np.sqrt(np.mean(v * v))),
                     "std": float(v.std()), "max": float(v.max()), "n": int(v.size)}
    return out


def flatten_errors(stats: dict[str, dict[str, float]]) -> dict[str, float]:
    """``{"px": {"rms": ..}, "mm": {..}}`` -> ``{"rms_px": .., "rms_mm": .., ..., "n": N}``.

    The flat form is what ``foodvision calib ... --json`` prints under ``errors``.
    """
    flat: dict[str, float] = {}
    for unit in ("px", "mm"):
        if unit in stats:
            for k in _KEYS:
                flat[f"{k}_{unit}"] = stats[unit][k]
    flat["n"] = int(stats.get("px", stats.get("mm", {})).get("n", 0))
    return flat


def covariance_from_jacobian(J: np.ndarray, residuals: np.ndarray) -> tuple[np.ndarray, float, float]:
    """First-order covariance of a least-squares estimate.

    Parameters
    ----------
    J : ndarray, shape (m, p)
        Jacobian of the residuals at the solution.
    residuals : ndarray, shape (m,)
        Residuals at the solution.

    Returns
    -------
    cov : ndarray, shape (p, p)
        ``sigma^2 (J^T J)^-1`` through the SVD of the column-scaled ``J``.
        Singular values below ``eps * s_max`` are raised to that floor, so a
        direction the data do not determine gets a huge (finite) variance --
        never zero, which would claim certainty where there is none.
    sigma2 : float
        Residual variance ``SSR / (m - p)`` (the a-posteriori variance factor).
    cond : float
        Condition number of the column-scaled ``J`` (large: near-degenerate
        geometry).
    """
    m, p = J.shape
    dof = max(m - p, 1)
    sigma2 = float(residuals @ residuals) / dof
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    Js = J / scale
    U, sv, Vt = np.linalg.svd(Js, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    floor = sv[0] * np.finfo(np.float64).eps if sv[0] > 0 else 1.0
    inv2 = 1.0 / np.maximum(sv, floor) ** 2
    cov_s = (Vt.T * inv2) @ Vt
    cov = sigma2 * cov_s / np.outer(scale, scale)
    cov = 0.5 * (cov + cov.T)
    return cov, sigma2, cond


def find_outliers(distances: np.ndarray, dims: int, threshold: float = 3.0,
                  floor: float = 1e-6) -> tuple[list[int], float]:
    """Indices of points whose residual is beyond ``threshold`` robust sigmas.

    sigma is estimated robustly from the residual norms: for ``dims``-D
    Gaussian residuals ``median(|r|) = sigma * sqrt(chi2_dims median)``
    (1.1774 sigma in 2-D, 0.6745 sigma in 1-D).  A point is flagged when its
    distance exceeds ``threshold * sigma * sqrt(dims)`` (and ``floor``, so that
    round-off on exact data flags nothing) -- a report only, the solvers never
    drop points silently.

    Parameters
    ----------
    distances : ndarray, shape (N,)
        Residual norms (px or mm), >= 0.
    dims : {1, 2, 3}
        Dimension of each residual (2 for image points, 1 for the line-scan
        detector).
    threshold : float, default 3.0
        In robust sigmas.
    floor : float, default 1e-6
        Smallest distance ever flagged (same unit as ``distances``).

    Returns
    -------
    indices : list of int
    sigma : float
        The robust per-axis sigma.
    """
    distances = as_float_array(distances, "distances", ndim=1)
    if distances.size == 0:
        raise ValueError("distances must hold at least one residual norm, got an empty array")
    factors = {1: 0.6744897501960817, 2: 1.1774100225154747, 3: 1.5381722544550522}
    if dims not in factors:
        raise ValueError(f"dims must be 1, 2 or 3 (the dimension of each residual), got {dims!r}")
    med = float(np.median(distances))
    factor = factors[dims]
    sigma = med / factor
    limit = max(threshold * sigma * np.sqrt(dims), floor)  # floor: exact data has no outliers
    return [int(i) for i in np.flatnonzero(distances > limit)], sigma


def input_hash(*arrays: np.ndarray, extra: str = "") -> str:
    """SHA-256 of the calibration inputs, ``"sha256:<64 hex digits>"``.

    Parameters
    ----------
    *arrays : ndarray
        The input arrays (hashed as C-ordered float64 with their shapes).
    extra : str
        Further inputs that change the result (sensor constants, options).
    """
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(extra.encode())
    return "sha256:" + h.hexdigest()
