"""Contaminant detection on a (compensated) X-ray image: noise-based threshold, components, decisions.

Method
------
1. The residual image ``r`` (extra attenuation: the compensated image, or the
   X-ray image minus an X-ray-only background for the baseline) is smoothed
   with a Gaussian matched to the smallest objects of interest (normalised
   convolution over the valid pixels).
2. Local noise: ``sigma(u, t)`` is predicted per pixel from the photon
   statistics, ``sigma_q^2 / T`` (T the predicted transmission; Poisson noise
   of ``-ln I`` has variance ``1 / (N0 T)``), plus a model-uncertainty term
   ``(registration_px * |grad f_XL(D)|)^2`` that grows where the pseudo image
   is steep (fillet rims, where a fraction of a pixel of range misregistration
   changes the prediction).  ``sigma_q`` and the smoothing gain are then fixed
   from the data: ``z = r_s / (c sigma)`` with ``c`` the robust (MAD) scale
   of ``r_s / sigma`` over the product, so ``z`` is N(0, 1) on clean meat.
3. Threshold for a chosen false-alarm rate: the expected Euler characteristic
   of the excursion set of a smooth Gaussian field (random-field theory,
   :func:`detection_threshold`) over the searched pixels, with the resel size
   of the total smoothing (matched filter and detector blur); ``alpha`` is
   the expected number of noise-only detections per product.
4. Seeds ``z > t`` grown into the connected region ``z > hysteresis * t``
   (8-connectivity); regions smaller than ``min_size_px`` are dropped.
5. Every detection has its position (tick, detector pixel, and mm), size
   (largest extent, mm), contrast (peak and integrated extra attenuation) and
   score; a product with any detection is rejected.

References: Worsley et al. (1996), "A unified statistical approach for
determining significant signals in images of cerebral activation"
(Euler-characteristic thresholds), doi:10.1002/(SICI)1097-0193(1996)4:1<58::AID-HBM4>3.0.CO;2-O.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage as ndi
from scipy.special import ndtri

from foodvision._validation import check_positive

__all__ = ["Detection", "detection_threshold", "noise_sigma", "fit_noise_model", "detect_contaminants",
           "xray_background"]


@dataclass
class Detection:
    """One detected blob.

    Attributes
    ----------
    tick : float
        Centroid, encoder ticks (absolute).
    u : float
        Centroid, detector pixels.
    along_mm, across_mm : float
        Position along the belt (tick * pitch) and across (u times the
        detector pitch projected to the belt), mm.
    size_mm : float
        Largest extent of the region (the larger of its along and across extents), mm.
    area_px : int
    contrast : float
        Peak extra attenuation (units of -ln I) in the region.
    integrated : float
        Sum of the extra attenuation over the region times the pixel area (mm^2).
    score : float
        Peak z (noise standard deviations).
    bbox : list of 4 int
        (tick0, tick1, u0, u1), inclusive.
    """

    tick: float
    u: float
    along_mm: float
    across_mm: float
    size_mm: float
    area_px: int
    contrast: float
    integrated: float
    score: float
    bbox: list

    def to_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def detection_threshold(false_alarm_rate: float, n_pixels: int, smooth_sigma_px: float) -> float:
    """z threshold giving ``false_alarm_rate`` noise-only detections per image (random-field theory).

    For a smooth Gaussian random field of ``R`` resolution elements (resels,
    ``R = n_pixels / FWHM^2`` with ``FWHM = sqrt(8 ln 2) s`` of the total
    smoothing kernel), the probability that its maximum exceeds ``t`` is
    approximately the expected Euler characteristic of the excursion set,
    ``R (4 ln 2) (2 pi)^(-3/2) t exp(-t^2 / 2)`` (Worsley et al. 1996; the
    boundary terms are negligible at high ``t``).  Solved for ``t`` by
    bisection.  (Bonferroni over resels would underestimate the rate several
    times at these thresholds.)

    Parameters
    ----------
    false_alarm_rate : float
        Expected noise-only detections per image, in (0, 1).
    n_pixels : int
        Pixels searched.
    smooth_sigma_px : float
        Total Gaussian smoothing (pixels): matched filter and detector blur combined.

    Returns
    -------
    float

    References
    ----------
    Worsley, K. J. et al. (1996), Human Brain Mapping 4, 58-73,
    doi:10.1002/(SICI)1097-0193(1996)4:1<58::AID-HBM4>3.0.CO;2-O.
    """
    if not 0.0 < false_alarm_rate < 1.0:
        raise ValueError(f"false_alarm_rate must be in (0, 1), got {false_alarm_rate}")
    s = max(float(smooth_sigma_px), 0.5)
    resels = max(1.0, n_pixels / (8.0 * math.log(2.0) * s * s))
    c = resels * 4.0 * math.log(2.0) * (2.0 * math.pi) ** -1.5

    def ec(t):
        return c * t * math.exp(-0.5 * t * t)

    lo, hi = 1.0, 40.0  # ec is decreasing for t > 1
    if ec(lo) <= false_alarm_rate:
        return float(ndtri(1.0 - false_alarm_rate))
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if ec(mid) > false_alarm_rate:
            lo = mid
        else:
            hi = mid
    return float(hi)


def _ec_threshold(false_alarm_rate: float, resels: list[float]) -> float:
    c = sum(resels) * 4.0 * math.log(2.0) * (2.0 * math.pi) ** -1.5
    lo, hi = 1.0, 40.0
    if c * lo * math.exp(-0.5) <= false_alarm_rate:
        return float(ndtri(1.0 - false_alarm_rate))
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if c * mid * math.exp(-0.5 * mid * mid) > false_alarm_rate:
            lo = mid
        else:
            hi = mid
    return float(hi)


def _kernels(smooth_sigma_px: float, n_orientations: int, along_px: float, across_px: float):
    """The isotropic matched filter and ``n_orientations`` elongated ones (for slivers), float32, sum 1."""
    out = []
    for sa, sb, th in [(smooth_sigma_px, smooth_sigma_px, 0.0)] + [
            (along_px, across_px, math.pi * i / n_orientations) for i in range(n_orientations)]:
        half = int(math.ceil(3.0 * max(sa, sb)))
        y, x = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
        a = x * math.cos(th) + y * math.sin(th)
        b = -x * math.sin(th) + y * math.cos(th)
        k = np.exp(-0.5 * (a / sa) ** 2 - 0.5 * (b / sb) ** 2)
        out.append(((k / k.sum()).astype(np.float32), (sa, sb)))
    return out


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
    drops at the product's rim as a plain X-ray inspector's would.
    """
    a = np.where(mask, A, 0.0)
    b = ndi.median_filter(a, size=(1, size), mode="nearest")
    return ndi.median_filter(b, size=(size, 1), mode="nearest")


def detect_contaminants(residual, sigma, valid, *, false_alarm_rate: float = 0.01, smooth_sigma_px: float = 1.0,
                        blur_sigma_px: float = 0.6, min_size_px: int = 3, hysteresis: float = 0.6,
                        tick0: int = 0, u0: int = 0, pitch_mm: float = 0.4, pixel_mm: float = 0.368,
                        max_detections: int = 50, n_orientations: int = 0, along_px: float = 2.5,
                        across_px: float = 0.7) -> tuple[list[Detection], dict]:
    """Detect blobs of extra attenuation.

    Parameters
    ----------
    residual : ndarray, shape (T, U)
        Extra attenuation image (ticks x detector pixels).
    sigma : ndarray, shape (T, U)
        Relative local noise (:func:`noise_sigma`).
    valid : ndarray of bool, shape (T, U)
        Pixels to search (the product, with known range).
    false_alarm_rate : float
        Expected noise-only detections per image.
    smooth_sigma_px : float
        Matched-filter Gaussian sigma (pixels).
    blur_sigma_px : float
        Detector blur (pixels), enters the resolution-cell size.
    min_size_px : int
        Smallest region kept (pixels).
    hysteresis : float
        Region-growing threshold as a fraction of the seed threshold.
    tick0, u0 : int
        Absolute tick and detector pixel of ``residual[0, 0]``.
    pitch_mm, pixel_mm : float
        mm per tick along the belt and per detector pixel across (at the belt).
    n_orientations : int
        Besides the isotropic filter, this many elongated Gaussian matched
        filters (sigma ``along_px`` x ``across_px``, orientations pi k / n)
        for thin slivers (bone splinters); z is the maximum over the filters,
        each normalised by its own robust scale, and the threshold accounts
        for all of them (sum of their Euler characteristics).

    Returns
    -------
    detections : list of Detection
    info : dict
        ``threshold`` (z), ``scale`` (the data-driven noise scale c),
        ``n_pixels`` searched, ``z_max``.
    """
    r = np.asarray(residual, np.float64)
    s = np.asarray(sigma, np.float64)
    v = np.asarray(valid, bool)
    if r.ndim != 2 or r.shape != s.shape or r.shape != v.shape:
        raise ValueError(f"residual, sigma and valid must be 2-D arrays of one shape, "
                         f"got {r.shape}, {s.shape}, {v.shape}")
    check_positive(smooth_sigma_px, "smooth_sigma_px")
    if not 0 < hysteresis <= 1:
        raise ValueError(f"hysteresis must be in (0, 1], got {hysteresis}")
    n = int(v.sum())
    info = {"threshold": float("nan"), "scale": float("nan"), "n_pixels": n, "z_max": float("nan")}
    if n < 16:
        return [], info
    import cv2

    rv = np.where(v, np.nan_to_num(r), 0.0).astype(np.float32)
    wv = v.astype(np.float32)
    sinv = np.where(v & (s > 0), 1.0 / np.where(s > 0, s, 1.0), 0.0)
    z = np.full(r.shape, -np.inf)
    resels = []
    scale = float("nan")
    for k, (sa, sb) in _kernels(smooth_sigma_px, int(n_orientations), along_px, across_px):
        num = cv2.filter2D(rv, -1, k, borderType=cv2.BORDER_CONSTANT).astype(np.float64)
        den = cv2.filter2D(wv, -1, k, borderType=cv2.BORDER_CONSTANT).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            rs = np.where(den > 0.3, num / np.maximum(den, 1e-6), 0.0)
        zr = rs * sinv
        vals = zr[v]
        med = float(np.median(vals))
        sc = 1.4826 * float(np.median(np.abs(vals - med)))
        if not sc > 0:
            continue
        if not scale == scale:
            scale = sc
        z = np.maximum(z, np.where(v, (zr - med) / sc, 0.0))
        fx = math.hypot(sa, blur_sigma_px)
        fy = math.hypot(sb, blur_sigma_px)
        resels.append(max(1.0, n / (8.0 * math.log(2.0) * fx * fy)))
    if not resels:
        return [], info
    z = np.where(v, z, 0.0)
    t = _ec_threshold(false_alarm_rate, resels)
    info.update(threshold=t, scale=scale, z_max=float(z.max()))
    seeds = z > t
    if not seeds.any():
        return [], info
    low = z > hysteresis * t
    lab, nlab = ndi.label(low, structure=np.ones((3, 3), bool))
    keep = np.unique(lab[seeds])
    keep = keep[keep > 0]
    dets = []
    objs = ndi.find_objects(lab)
    for k in keep:
        sl = objs[k - 1]
        m = lab[sl] == k
        area = int(m.sum())
        if area < int(min_size_px):
            continue
        tt, uu = np.nonzero(m)
        tt = tt + sl[0].start
        uu = uu + sl[1].start
        rr = r[tt, uu]
        zz = z[tt, uu]
        w = np.clip(rr, 0, None) + 1e-12
        ext_t = (tt.max() - tt.min() + 1) * pitch_mm
        ext_u = (uu.max() - uu.min() + 1) * pixel_mm
        tc = float(np.sum(w * tt) / np.sum(w)) + tick0
        uc = float(np.sum(w * uu) / np.sum(w)) + u0
        dets.append(Detection(tick=tc, u=uc, along_mm=tc * pitch_mm, across_mm=uc * pixel_mm,
                              size_mm=float(max(ext_t, ext_u)), area_px=area, contrast=float(np.nanmax(rr)),
                              integrated=float(np.nansum(rr) * pitch_mm * pixel_mm), score=float(zz.max()),
                              bbox=[int(tt.min() + tick0), int(tt.max() + tick0), int(uu.min() + u0),
                                    int(uu.max() + u0)]))
    dets.sort(key=lambda d: -d.score)
    return dets[:max_detections], info
