"""Random-field thresholds of the contaminant detector: the z giving a chosen false-alarm rate.

The whitened matched-filter field is, under the null, a smooth unit Gaussian random field over the
searched region.  The expected Euler characteristic of its excursion set above ``t`` approximates the
probability that its maximum exceeds ``t`` (random-field theory); solving it for the expected number of
noise-only detections per product gives the threshold.  The field's roughness is estimated from the data
(:func:`estimate_smoothness`); an elongated filter family adds its roughness in orientation
(:func:`orientation_roughness`, a rotation-space random field).

References: Worsley et al. (1996), doi:10.1002/(SICI)1097-0193(1996)4:1<58::AID-HBM4>3.0.CO;2-O;
Kiebel et al. (1999), doi:10.1006/nimg.1999.0508; Shafie et al. (2003), doi:10.1214/aos/1074290326.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtri

from foodvision._validation import check_positive
from foodvision.xray._templates import gaussian_template

__all__ = ["check_false_alarm_rate", "detection_threshold", "euler_threshold", "estimate_smoothness",
           "orientation_roughness"]


def check_false_alarm_rate(false_alarm_rate) -> float:
    """Return ``float(false_alarm_rate)`` after checking it lies in (0, 1) (expected detections per product).

    Raises
    ------
    ValueError
        Naming the parameter and the value, when it is not a number in the open interval (0, 1).
    """
    try:
        rate = float(false_alarm_rate)
    except (TypeError, ValueError):
        raise ValueError(f"false_alarm_rate must be a number in (0, 1) (expected noise-only detections per "
                         f"product), got {false_alarm_rate!r}") from None
    if not 0.0 < rate < 1.0:
        raise ValueError(f"false_alarm_rate must be in (0, 1), got {false_alarm_rate}")
    return rate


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
    :func:`~foodvision.xray.detection.detect_contaminants` uses :func:`euler_threshold` with the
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
        kp = gaussian_template(along_px, across_px, th + eps, dtype=np.float64)
        km = gaussian_template(along_px, across_px, th - eps, dtype=np.float64)
        k0 = gaussian_template(along_px, across_px, th, dtype=np.float64)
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
    check_false_alarm_rate(false_alarm_rate)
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
