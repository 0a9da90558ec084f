"""Contaminant detection on a (compensated) X-ray image: noise-based threshold, components, decisions.

Method
------
1. Local noise: ``sigma(u, t)`` is predicted per pixel from the photon
   statistics (Poisson noise of ``-ln I`` has variance ``1 / (N0 T)``, T the
   predicted transmission), a T-independent floor (range noise through
   f_XL) and a model-uncertainty term ``(registration_px * |grad f_XL(D)|)^2``
   that grows where the pseudo image is steep (fillet rims); the coefficients
   are fitted to the data (:func:`fit_noise_model`).
2. Whitened matched filter (:func:`whitened_filter`): the generalised-least-
   squares amplitude of a Gaussian blob of the fragment scale (sigma 1 px,
   about the 2-3 mm fragment blurred by the detector; it integrates over the
   several lines a fragment spans) divided by its standard error, summed over
   the searched pixels only, so the statistic stays N(0, 1) up to the rim.
   The result is re-scaled by its robust (MAD) scale over the product.
3. Threshold for a chosen false-alarm rate: the expected Euler characteristic
   of the excursion set (random-field theory, :func:`euler_threshold`) over
   the searched region (area and boundary), with the field's roughness
   estimated from the data (:func:`estimate_smoothness`); ``alpha`` is the
   expected number of noise-only detections per product.
4. Seeds ``z > t`` grown into the connected region ``z > hysteresis * t``
   (8-connectivity); regions smaller than ``min_size_px`` are dropped.
5. Every detection has its position (tick, detector pixel, and mm), size
   (largest extent, mm), contrast (peak and integrated extra attenuation) and
   score; a product with any detection is rejected.

References: Worsley et al. (1996), "A unified statistical approach for
determining significant signals in images of cerebral activation"
(Euler-characteristic thresholds), doi:10.1002/(SICI)1097-0193(1996)4:1<58::AID-HBM4>3.0.CO;2-O;
Kiebel et al. (1999), smoothness estimation, doi:10.1006/nimg.1999.0508.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage as ndi
from scipy.special import ndtri

from foodvision._validation import check_positive

__all__ = ["Detection", "detection_threshold", "euler_threshold", "estimate_smoothness", "orientation_roughness",
           "whitened_filter",
           "noise_sigma", "fit_noise_model", "detect_contaminants", "xray_background"]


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
    times at these thresholds.)  The resel form for a known smoothing;
    :func:`detect_contaminants` uses :func:`euler_threshold` with the
    roughness estimated from the data and the boundary term.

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
    s = max(float(smooth_sigma_px), 0.5)
    # The resel form is the isotropic, boundary-free case of euler_threshold:
    # Gaussian smoothing of white noise with sigma s gives lambda = 1 / (2 s^2).
    lam = 1.0 / (2.0 * s * s)
    n_eff = max(float(n_pixels), 8.0 * math.log(2.0) * s * s)  # at least one resel
    return euler_threshold(false_alarm_rate, n_eff, 0.0, [(lam, lam)])


def _gauss_kernel(sa: float, sb: float, th: float, dtype=np.float32) -> np.ndarray:
    """Gaussian blob of sigmas ``(sa, sb)`` with its ``sa`` axis at angle ``th`` (rad) from the u axis, sum 1."""
    half = int(math.ceil(3.0 * max(sa, sb)))
    y, x = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
    a = x * math.cos(th) + y * math.sin(th)
    b = -x * math.sin(th) + y * math.cos(th)
    k = np.exp(-0.5 * (a / sa) ** 2 - 0.5 * (b / sb) ** 2)
    return (k / k.sum()).astype(dtype)


def _kernels(smooth_sigma_px: float, n_orientations: int, along_px: float, across_px: float):
    """The isotropic matched filter and ``n_orientations`` elongated ones (for slivers), float32, sum 1."""
    return [(_gauss_kernel(sa, sb, th), (sa, sb)) for sa, sb, th in [(smooth_sigma_px, smooth_sigma_px, 0.0)] + [
            (along_px, across_px, math.pi * i / n_orientations) for i in range(n_orientations)]]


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


def estimate_smoothness(z, valid) -> tuple[float, float]:
    """Roughness of a unit-variance random field from its first differences (along ticks, across pixels).

    For a stationary Gaussian field of unit variance with Gaussian
    autocorrelation, ``Var(z[i+1] - z[i]) = 2 (1 - rho)`` with
    ``rho = exp(-lambda / 2)``, ``lambda = Var(dz/dx)`` (per pixel^2); so
    ``lambda = -2 ln(1 - Var(diff) / 2)``, exact for Gaussian smoothing of
    white noise (``lambda = 1 / (2 s^2)``) and the usual estimator otherwise
    (Forman et al. 1995; Kiebel et al. 1999).  The variance is the robust
    (1.4826 MAD)^2 of the differences between neighbouring valid pixels, so a
    few contaminants do not bias it.

    Parameters
    ----------
    z : ndarray, shape (T, U)
        Normalised field (unit variance under the null).
    valid : ndarray of bool, shape (T, U)

    Returns
    -------
    lam_t, lam_u : float
        ``Var(dz/dt)`` and ``Var(dz/du)`` (1 / pixel^2); NaN when fewer than
        100 neighbouring pairs exist.

    References
    ----------
    Kiebel, S. J. et al. (1999), "Robust smoothness estimation in statistical parametric maps
    using standardized residuals from the general linear model", NeuroImage 10, 756-766,
    doi:10.1006/nimg.1999.0508.
    """
    z = np.asarray(z, np.float64)
    v = np.asarray(valid, bool)
    out = []
    for a, b, m in ((z[1:], z[:-1], v[1:] & v[:-1]), (z[:, 1:], z[:, :-1], v[:, 1:] & v[:, :-1])):
        d = (a - b)[m]
        if d.size < 100:
            out.append(float("nan"))
            continue
        d = d[::max(1, d.size // 20000)]  # a regular subsample of ~20 000 differences is plenty (speed)
        vd = (1.4826 * float(np.median(np.abs(d - np.median(d))))) ** 2
        rho = min(max(1.0 - 0.5 * vd, 1e-3), 1.0 - 1e-9)
        out.append(-2.0 * math.log(rho))
    return out[0], out[1]


def orientation_roughness(along_px: float, across_px: float, n_angles: int = 8) -> float:
    """Roughness in orientation ``Var(dz/dtheta)`` (1 / rad^2) of an elongated Gaussian matched filter.

    For white noise (the photon noise of the line is white: ``docs/inspection.md``)
    filtered by the unit-energy kernel ``k_theta / ||k_theta||``,
    ``Var(dz/dtheta) = ||dk/dtheta||^2 / ||k||^2``; for a continuous Gaussian of
    sigmas ``(sa, sb)`` that is ``(sa^2 - sb^2)^2 / (4 sa^2 sb^2)``.  Computed on
    the pixel grid from the sampled kernels (central difference of 1e-3 rad,
    mean over ``n_angles`` orientations), so truncation and sampling are
    included.  (It could also be estimated from the data like the spatial
    roughness, but with a bank's coarse orientation step the difference
    estimator is biased; the kernel formula is exact for white noise.)

    Parameters
    ----------
    along_px, across_px : float
        Sigmas of the filter along and across its long axis (pixels), > 0.
    n_angles : int
        Orientations averaged over [0, pi).

    Returns
    -------
    float

    References
    ----------
    Shafie, Kh. et al. (2003), Annals of Statistics 31, 1732-1771, doi:10.1214/aos/1074290326.
    """
    check_positive(along_px, "along_px")
    check_positive(across_px, "across_px")
    if int(n_angles) < 1:
        raise ValueError(f"n_angles must be >= 1 (orientations averaged over), got {n_angles!r}")
    eps = 1e-3
    vals = []
    for i in range(int(n_angles)):
        th = math.pi * i / int(n_angles)
        kp = _gauss_kernel(along_px, across_px, th + eps, dtype=np.float64)
        km = _gauss_kernel(along_px, across_px, th - eps, dtype=np.float64)
        k0 = _gauss_kernel(along_px, across_px, th, dtype=np.float64)
        vals.append(float(np.sum((kp - km) ** 2)) / (2.0 * eps) ** 2 / float(np.sum(k0 * k0)))
    return float(np.mean(vals))


def euler_threshold(false_alarm_rate: float, n_pixels: float, boundary_px: float, lambdas,
                    rotations=()) -> float:
    """z threshold for ``false_alarm_rate`` expected noise-only excursions of a 2-D field with a boundary.

    Expected Euler characteristic of the excursion set ``{z > t}`` of a unit
    Gaussian field over a region of area ``n_pixels`` and perimeter
    ``boundary_px`` (Worsley et al. 1996, eq. for D = 2 with the boundary
    term), summed over the fields of a filter bank (a union bound):

    ``sum_f [ n sqrt(lt lu) (2 pi)^(-3/2) t e^(-t^2/2) + (P / 2) sqrt((lt + lu) / 2) (2 pi)^(-1) e^(-t^2/2) ]``

    with ``(lt, lu)`` the field's roughness (:func:`estimate_smoothness`).
    At high ``t`` this is the probability that the field's maximum exceeds ``t``.

    A family of one elongated filter at ``K`` orientations (``rotations``) is
    a rotation-space random field ``z(t, u, theta)`` (Shafie et al. 2003) over
    the region times the circle of orientations (period pi).  Its EC over
    that 3-D parameter set, with the circle's length ``pi sqrt(lam_theta)``
    in units of the field's roughness in theta (the circle's own EC is 0),
    is

    ``pi sqrt(lam_theta) [ n sqrt(lt lu) rho_3(t) + (P / 2) sqrt((lt + lu) / 2) rho_2(t) + rho_1(t) ]``

    with the EC densities ``rho_3 = (2 pi)^-2 (t^2 - 1) e^(-t^2/2)``,
    ``rho_2 = (2 pi)^(-3/2) t e^(-t^2/2)``, ``rho_1 = (2 pi)^-1 e^(-t^2/2)``
    (spatial and orientation derivatives of a symmetric kernel's field are
    uncorrelated, so the metric is block-diagonal).  The maximum over ``K``
    discrete orientations is at most the supremum over the circle, so this
    over-counts slightly for a sparse bank; each family contributes the
    smaller of this and the union bound over its ``K`` fields.

    Parameters
    ----------
    false_alarm_rate : float
        Expected noise-only detections per image, in (0, 1).
    n_pixels : float
        Searched area (pixels).
    boundary_px : float
        Perimeter of the searched region (pixels).
    lambdas : sequence of (float, float)
        ``(lam_t, lam_u)`` of each separate field in the bank (1 / pixel^2);
        may be empty when ``rotations`` is not.
    rotations : sequence of (float, float, float, int)
        ``(lam_t, lam_u, lam_theta, K)`` of each rotation family: the spatial
        roughness of its axis-aligned member (a rotated member has the
        rotated metric: same determinant and trace), its roughness in
        orientation (1 / rad^2, :func:`orientation_roughness`) and its number
        of orientations.

    Returns
    -------
    float

    References
    ----------
    Worsley, K. J. et al. (1996), Human Brain Mapping 4, 58-73,
    doi:10.1002/(SICI)1097-0193(1996)4:1<58::AID-HBM4>3.0.CO;2-O.
    Shafie, Kh., Sigal, B., Siegmund, D. O. and Worsley, K. J. (2003), "Rotation space random fields
    with an application to fMRI data", Annals of Statistics 31, 1732-1771, doi:10.1214/aos/1074290326.
    """
    if not 0.0 < false_alarm_rate < 1.0:
        raise ValueError(f"false_alarm_rate must be in (0, 1), got {false_alarm_rate}")
    lambdas = [(float(a), float(b)) for a, b in lambdas]
    try:
        rotations = [(float(a), float(b), float(c), int(k)) for a, b, c, k in rotations]
    except (TypeError, ValueError):
        raise ValueError(f"rotations must be a list of (lam_t, lam_u, lam_theta, n_orientations), "
                         f"got {rotations!r}") from None
    if (not lambdas and not rotations) or any(not (a > 0 and b > 0) for a, b in lambdas):
        raise ValueError(f"lambdas must be a list of positive (lam_t, lam_u) pairs (non-empty unless rotations "
                         f"are given), got {lambdas}")
    if any(not (a > 0 and b > 0 and c > 0 and k >= 1) for a, b, c, k in rotations):
        raise ValueError(f"rotations must hold positive (lam_t, lam_u, lam_theta) and n_orientations >= 1, "
                         f"got {rotations}")
    c2 = sum(n_pixels * math.sqrt(a * b) for a, b in lambdas) * (2.0 * math.pi) ** -1.5
    c1 = sum(0.5 * boundary_px * math.sqrt(0.5 * (a + b)) for a, b in lambdas) / (2.0 * math.pi)

    def ec_rot(t):
        e = math.exp(-0.5 * t * t)
        out = 0.0
        for a, b, c, k in rotations:
            l2, l1 = n_pixels * math.sqrt(a * b), 0.5 * boundary_px * math.sqrt(0.5 * (a + b))
            union = k * (l2 * (2.0 * math.pi) ** -1.5 * t + l1 / (2.0 * math.pi)) * e
            rot = math.pi * math.sqrt(c) * (l2 * (2.0 * math.pi) ** -2 * (t * t - 1.0)
                                            + l1 * (2.0 * math.pi) ** -1.5 * t + (2.0 * math.pi) ** -1) * e
            out += min(union, rot)
        return out

    def ec(t):
        return (c2 * t + c1) * math.exp(-0.5 * t * t) + (ec_rot(t) if rotations else 0.0)

    lo, hi = 1.0, 40.0  # ec is decreasing for t >= 1
    if ec(lo) <= false_alarm_rate:
        return float(ndtri(1.0 - false_alarm_rate))
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if ec(mid) > false_alarm_rate:
            lo = mid
        else:
            hi = mid
    return float(hi)


def whitened_filter(residual, sigma, valid, kernel) -> np.ndarray:
    """Matched-filter z of a heteroscedastic image: ``(k * (r / s^2)) / sqrt(k^2 * (1 / s^2))`` over valid pixels.

    The generalised-least-squares amplitude of a blob of shape ``k`` in
    independent noise of per-pixel standard deviation ``s`` (photon noise
    depends on the local transmission), divided by its standard error, with
    the sums taken over the valid pixels only: at the rim of the searched
    region the statistic stays N(0, 1) under the null (it uses fewer pixels
    instead of treating the missing ones as zeros), so the search can come
    close to the edge without a separate rim rule.

    Parameters
    ----------
    residual, sigma : ndarray, shape (T, U)
        Extra attenuation and its predicted noise standard deviation.
    valid : ndarray of bool, shape (T, U)
    kernel : ndarray, shape (h, w)
        Blob template (symmetric under 180-degree rotation).

    Returns
    -------
    ndarray, shape (T, U)
        z (0 outside ``valid``).
    """
    import cv2

    v = np.asarray(valid, bool)
    s = np.asarray(sigma, np.float64)
    w = np.where(v & (s > 0), 1.0 / np.where(s > 0, s, 1.0) ** 2, 0.0)
    x = np.where(v, np.nan_to_num(np.asarray(residual, np.float64)), 0.0)
    k = np.asarray(kernel, np.float32)
    num = cv2.filter2D((x * w).astype(np.float32), -1, k, borderType=cv2.BORDER_CONSTANT).astype(np.float64)
    den = cv2.filter2D(w.astype(np.float32), -1, k * k, borderType=cv2.BORDER_CONSTANT).astype(np.float64)
    ok = v & (den > 0)
    return np.where(ok, num / np.sqrt(np.where(ok, den, 1.0)), 0.0)


def detect_contaminants(residual, sigma, valid, *, false_alarm_rate: float = 0.01, smooth_sigma_px: float = 1.0,
                        blur_sigma_px: float = 0.6, min_size_px: int = 3, hysteresis: float = 0.6,
                        tick0: int = 0, u0: int = 0, pitch_mm: float = 0.4, pixel_mm: float = 0.368,
                        max_detections: int = 50, n_orientations: int = 0, along_px: float = 1.4,
                        across_px: float = 0.9, return_field: bool = False) -> tuple[list[Detection], dict]:
    """Detect blobs of extra attenuation (whitened matched filter, random-field threshold).

    Parameters
    ----------
    residual : ndarray, shape (T, U)
        Extra attenuation image (ticks x detector pixels).
    sigma : ndarray, shape (T, U)
        Predicted local noise standard deviation (:func:`fit_noise_model`);
        only its shape matters, the scale is re-fixed from the data.
    valid : ndarray of bool, shape (T, U)
        Pixels to search (the product, with known range).
    false_alarm_rate : float
        Expected noise-only detections per image.
    smooth_sigma_px : float
        Matched-filter Gaussian sigma (pixels): the 2-3 mm fragment scale
        (blurred by the detector) is about 1 pixel.
    blur_sigma_px : float
        Detector blur (pixels); sets the noise roughness only when it cannot
        be estimated from the data (fewer than 100 neighbouring pixels).
    min_size_px : int
        Smallest region kept (pixels).
    hysteresis : float
        Region-growing threshold as a fraction of the seed threshold.
    tick0, u0 : int
        Absolute tick and detector pixel of ``residual[0, 0]``.
    pitch_mm, pixel_mm : float
        mm per tick along the belt and per detector pixel across (at the belt).
    max_detections : int
        Most detections returned (highest scores).
    n_orientations : int
        Besides the isotropic filter, this many elongated Gaussian matched
        filters (sigma ``along_px`` x ``across_px``, orientations pi k / n)
        for thin slivers; z is the maximum over the filters and the threshold
        adds the rotation-space Euler characteristic of the family
        (:func:`euler_threshold` with ``rotations``) to the isotropic field's.
        Measured on the tuning passes it does not raise bone recall at equal
        false-positive rate (``docs/inspection.md``); default 0.
    along_px, across_px : float
        Sigmas of the elongated filters along and across their long axis (pixels), > 0.
    return_field : bool
        Also return the z field (``info["z"]``, float32, shape (T, U)) for reports.

    Returns
    -------
    detections : list of Detection
    info : dict
        ``threshold`` (z), ``scale`` (the data-driven noise scale c),
        ``n_pixels`` searched, ``z_max``, ``roughness`` ((lam_t, lam_u) of the isotropic field).

    Notes
    -----
    1. ``z_f = whitened_filter(r, sigma, valid, k_f)`` for each filter ``k_f``
       (photon noise whitened per pixel before filtering, normalised over the
       valid support, see :func:`whitened_filter`).
    2. Each ``z_f`` is re-centred and re-scaled by its robust median / MAD over
       the searched pixels (absorbs an error in the noise model's scale).
    3. The roughness of each field is estimated from the data
       (:func:`estimate_smoothness`; for the elongated family that of its
       theta = 0 member, with its roughness in orientation from
       :func:`orientation_roughness`) and the threshold set by the expected Euler
       characteristic (:func:`euler_threshold`) for ``false_alarm_rate``.
    4. Seeds ``z > t`` are grown into ``z > hysteresis * t`` (8-connected);
       regions below ``min_size_px`` are dropped.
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
    if not 0.0 < false_alarm_rate < 1.0:
        raise ValueError(f"false_alarm_rate must be in (0, 1), got {false_alarm_rate}")
    if isinstance(n_orientations, bool) or int(n_orientations) != n_orientations or n_orientations < 0:
        raise ValueError(f"n_orientations must be an integer >= 0 (0: isotropic filter only), got {n_orientations!r}")
    if int(n_orientations) > 0:
        check_positive(along_px, "along_px")
        check_positive(across_px, "across_px")
    n = int(v.sum())
    info = {"threshold": float("nan"), "scale": float("nan"), "n_pixels": n, "z_max": float("nan"),
            "roughness": None}
    if n < 16:
        return [], info
    z = np.full(r.shape, -np.inf)
    lambdas, rot = [], []
    scale = float("nan")
    for i, (k, (sa, sb)) in enumerate(_kernels(smooth_sigma_px, int(n_orientations), along_px, across_px)):
        zf = whitened_filter(r, s, v, k)
        vals = zf[v]
        med = float(np.median(vals))
        sc = 1.4826 * float(np.median(np.abs(vals - med)))
        if not sc > 0:
            continue
        zf = np.where(v, (zf - med) / sc, 0.0)
        if i == 0 or not rot:  # the isotropic field, and the rotation family's first (axis-aligned) member
            lt, lu = estimate_smoothness(zf, v)
            if not (lt > 0 and lu > 0):  # too few pixels: the roughness of white noise through k and the blur
                # (at theta = 0 the kernel's first sigma lies along u, its second along t)
                lt = 1.0 / (2.0 * (sb * sb + blur_sigma_px ** 2))
                lu = 1.0 / (2.0 * (sa * sa + blur_sigma_px ** 2))
            if i == 0:
                scale = sc * float(np.median(s[v]))
                info["roughness"] = (round(lt, 4), round(lu, 4))
                lambdas.append((lt, lu))
            else:
                # the spatial metric of a rotated member is the rotated metric of this one (same
                # determinant and trace); its roughness in orientation from the kernel (white noise)
                rot.append([lt, lu, orientation_roughness(along_px, across_px), 0])
        if i >= 1 and rot:
            rot[0][3] += 1
        z = np.maximum(z, zf)
    if not lambdas and not rot:
        return [], info
    z = np.where(v, z, 0.0)
    boundary = int((v & ~ndi.binary_erosion(v, border_value=0)).sum())
    t = euler_threshold(false_alarm_rate, n, boundary, lambdas, rotations=rot)
    info.update(threshold=t, scale=scale, z_max=float(z.max()))
    if return_field:
        info["z"] = z.astype(np.float32)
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
