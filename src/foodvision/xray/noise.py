"""Local noise of an attenuation residual: the photon-noise model fitted to the data, and the X-ray-only background.

Photon noise of ``-ln I`` has variance proportional to ``1 / T`` (T the predicted transmission); errors of
the range through f_XL add a T-independent floor; a misregistration of range and X-ray adds
``(registration_px * |grad f_XL(D)|)^2`` where the pseudo X-ray is steep (fillet rims).  The detector
(:func:`foodvision.xray.detection.detect_contaminants`) whitens the residual with this standard deviation.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi

__all__ = ["noise_sigma", "fit_noise_model", "xray_background"]


def noise_sigma(transmission, pseudo=None, registration_px: float = 0.5) -> np.ndarray:
    """Relative local noise of an attenuation image (arbitrary scale; see module notes).

    ``sqrt(1 / T + (registration_px * |grad pseudo| / s0)^2)`` with ``s0`` the
    photon noise at T = 1 absorbed later by the data-driven scale; here the
    gradient term is expressed relative to a nominal ``s0 = 0.02``.
    """
    T = np.clip(np.asarray(transmission, np.float64), 1e-4, None)
    var = 1.0 / T
    if pseudo is not None and registration_px > 0:
        gu = np.gradient(pseudo, axis=1)
        gt = np.gradient(pseudo, axis=0) if pseudo.shape[0] > 1 else 0.0
        var = var + (registration_px * np.hypot(gu, gt) / 0.02) ** 2
    return np.sqrt(var)


def fit_noise_model(residual, transmission, valid, pseudo=None, registration_px: float = 0.5,
                    n_bins: int = 10) -> tuple[np.ndarray, dict]:
    """Local noise of a residual image from the data: ``var = a / T + b (+ registration term)``.

    Photon noise of ``-ln I`` has variance proportional to ``1 / T``; errors
    of the range (the stripe estimator's noise through f_XL) add a variance
    ``b`` that does not depend on T.  The residual is high-passed (minus its
    Gaussian local mean, sigma 2 px) so that contaminants and slow model
    errors do not inflate the estimate; in ``n_bins`` quantile bins of 1/T
    the robust variance (1.4826 MAD)^2 is taken and ``a, b >= 0`` fitted by
    weighted least squares.  With ``pseudo``, a term
    ``(registration_px |grad pseudo|)^2`` is added for the steep flanks.

    Parameters
    ----------
    residual, transmission : ndarray, shape (T, U)
    valid : ndarray of bool, shape (T, U)
    pseudo : ndarray, optional
    registration_px : float
    n_bins : int

    Returns
    -------
    sigma : ndarray, shape (T, U)
        Standard deviation (units of the residual; the detector still
        normalises by the data's robust scale).
    info : dict
        ``a``, ``b``.
    """
    r = np.asarray(residual, np.float64)
    T = np.clip(np.asarray(transmission, np.float64), 1e-4, None)
    v = np.asarray(valid, bool)
    if v.sum() < 10 * n_bins:
        return noise_sigma(T, pseudo, registration_px) * 0.02, {"a": float("nan"), "b": float("nan")}
    rv = np.where(v, r, 0.0)
    num = ndi.gaussian_filter(rv, 2.0, mode="constant")
    den = ndi.gaussian_filter(v.astype(float), 2.0, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        hp = rv - np.where(den > 0.2, num / den, 0.0)
    x = 1.0 / T[v]
    h = hp[v]
    edges = np.quantile(x, np.linspace(0, 1, n_bins + 1))
    xs, vs, ws = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (x >= lo) & (x <= hi)
        if m.sum() < 20:
            continue
        hm = h[m]
        mad = 1.4826 * np.median(np.abs(hm - np.median(hm)))
        xs.append(np.median(x[m]))
        vs.append(mad ** 2)
        ws.append(m.sum())
    xs, vs, ws = np.array(xs), np.array(vs), np.sqrt(np.array(ws, float))
    from scipy.optimize import nnls

    M = np.stack([xs, np.ones_like(xs)], axis=1)
    (a, b), _ = nnls(M * ws[:, None], vs * ws)
    if a <= 0 and b <= 0:
        a = float(np.median(vs / xs))
    var = a / T + b
    if pseudo is not None and registration_px > 0:
        gu = np.gradient(pseudo, axis=1)
        gt = np.gradient(pseudo, axis=0) if pseudo.shape[0] > 1 else 0.0
        var = var + (registration_px * np.hypot(gu, gt)) ** 2
    return np.sqrt(var), {"a": float(a), "b": float(b)}


def xray_background(A, mask, size: int = 15) -> np.ndarray:
    """X-ray-only background: separable median of the attenuation over ``size`` pixels (baseline).

    Pixels outside ``mask`` (belt) are set to 0 first, so the background
    drops at the product's rim as a plain X-ray inspector's would.  The value
    is ``scipy.ndimage.median_filter`` with ``size=(1, size)`` then
    ``(size, 1)``, ``mode="nearest"``, computed by a compiled running median
    (identical results for finite input; scipy itself for non-finite input).
    """
    a = np.where(mask, A, 0.0)
    size = int(size)
    if a.ndim != 2 or size < 1 or a.size == 0 or not np.isfinite(a).all():
        # NaN has no rank: leave such input to scipy (and its errors for bad shapes and sizes)
        b = ndi.median_filter(a, size=(1, size), mode="nearest")
        return ndi.median_filter(b, size=(size, 1), mode="nearest")
    from foodvision.xray._kernels import running_median_rows

    # the same two separable passes as scipy's median_filter (mode "nearest"), by a compiled
    # sorted-window running median: rows, then columns (as rows of the transpose)
    a = np.ascontiguousarray(a, np.float64)
    b = np.empty_like(a)
    running_median_rows(a, size, b)
    bt = np.ascontiguousarray(b.T)
    out = np.empty_like(bt)
    running_median_rows(bt, size, out)
    return np.ascontiguousarray(out.T)
