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

Steps 1 and 3 live in :mod:`foodvision.xray.noise` and :mod:`foodvision.xray.threshold` (their
functions are importable from here too); the detector's tuning is one :class:`DetectorParams`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage as ndi

from foodvision._validation import check_positive
from foodvision.xray._templates import matched_filters as _kernels  # also imported by tests and benchmarks
from foodvision.xray.noise import fit_noise_model, noise_sigma, xray_background
from foodvision.xray.threshold import (
    check_false_alarm_rate,
    detection_threshold,
    estimate_smoothness,
    euler_threshold,
    orientation_roughness,
)

__all__ = ["Detection", "DetectorParams", "DetectionWarning", "detection_threshold", "euler_threshold",
           "estimate_smoothness", "orientation_roughness", "whitened_filter", "noise_sigma", "fit_noise_model",
           "detect_contaminants", "xray_background"]


class DetectionWarning(UserWarning):
    """A product could not be inspected as specified (no f_XL yet, a bad line in it): it is rejected fail-safe.

    Raised through :func:`warnings.warn` by the inspector (:class:`foodvision.xray.pipeline.Inspector`)
    besides the product's ``reasons``; filter it with ``warnings.simplefilter("ignore", DetectionWarning)``.
    """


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




def _check_count(value, name: str, minimum: int, meaning: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum} ({meaning}), got {value!r}")
    return int(value)


@dataclass(frozen=True)
class DetectorParams:
    """The tuning of the contaminant detector (:func:`detect_contaminants`), validated once here.

    The image geometry (first tick and pixel, pitches) and the detector blur are not part of it: they
    come with each image.  :class:`~foodvision.xray.pipeline.InspectorConfig` holds one
    (``config.detector``), built from its fields of the same names.

    Attributes
    ----------
    false_alarm_rate : float
        Expected noise-only detections per image (per product), in (0, 1); sets the random-field
        threshold (:func:`~foodvision.xray.threshold.euler_threshold`).
    smooth_sigma_px : float
        Matched-filter Gaussian sigma (pixels), > 0: the 2-3 mm fragment scale (blurred by the
        detector) is about 1 pixel.
    min_size_px : int
        Smallest region kept (pixels), >= 0.
    hysteresis : float
        Region-growing threshold as a fraction of the seed threshold, in (0, 1].
    max_detections : int
        Most detections returned per image (highest scores), >= 0.
    n_orientations : int
        Besides the isotropic filter, this many elongated Gaussian matched filters (sigma ``along_px``
        x ``across_px``, orientations pi k / n) for thin slivers, >= 0; 0 (the default): the isotropic
        filter only (the bank did not raise bone recall at equal false-positive rate on the tuning
        passes, ``docs/inspection.md``).
    along_px, across_px : float
        Sigmas (pixels) of the elongated filters along and across their long axis, > 0.

    Raises
    ------
    ValueError
        Naming the attribute, the expected range and the value given.

    Examples
    --------
    >>> from foodvision.xray.detection import DetectorParams
    >>> p = DetectorParams(false_alarm_rate=0.02, n_orientations=6)
    >>> p.false_alarm_rate, p.n_orientations, p.min_size_px
    (0.02, 6, 3)
    """

    false_alarm_rate: float = 1e-2
    smooth_sigma_px: float = 1.0
    min_size_px: int = 3
    hysteresis: float = 0.6
    max_detections: int = 50
    n_orientations: int = 0
    along_px: float = 1.4
    across_px: float = 0.9

    def __post_init__(self) -> None:
        def put(name, value):
            object.__setattr__(self, name, value)

        put("false_alarm_rate", check_false_alarm_rate(self.false_alarm_rate))
        put("smooth_sigma_px", check_positive(self.smooth_sigma_px, "smooth_sigma_px"))
        put("min_size_px", _check_count(self.min_size_px, "min_size_px", 0, "smallest region kept, pixels"))
        try:
            hyst = float(self.hysteresis)
        except (TypeError, ValueError):
            hyst = float("nan")
        if not 0 < hyst <= 1:
            raise ValueError(f"hysteresis must be in (0, 1] (fraction of the seed threshold), got {self.hysteresis!r}")
        put("hysteresis", hyst)
        put("max_detections", _check_count(self.max_detections, "max_detections", 0, "detections kept per image"))
        put("n_orientations", _check_count(self.n_orientations, "n_orientations", 0,
                                           "0: isotropic filter only"))
        for name in ("along_px", "across_px"):
            value = getattr(self, name)
            try:
                ok = float(value) > 0 and math.isfinite(float(value))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"{name} must be > 0 pixels (sigma of the elongated filters), got {value!r}")
            put(name, float(value))

    def to_dict(self) -> dict:
        """The attributes as a plain dict (``DetectorParams(**p.to_dict()) == p``)."""
        return asdict(self)


_PARAM_NAMES = tuple(f.name for f in dataclasses.fields(DetectorParams))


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


def detect_contaminants(residual, sigma, valid, params: DetectorParams | None = None, *,
                        blur_sigma_px: float = 0.6, tick0: int = 0, u0: int = 0, pitch_mm: float = 0.4,
                        pixel_mm: float = 0.368, return_field: bool = False,
                        **overrides) -> tuple[list[Detection], dict]:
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
    params : DetectorParams, optional
        The detector's tuning (false-alarm rate, filter sigma, region growing, filter bank); default
        ``DetectorParams()``.
    blur_sigma_px : float
        Detector blur (pixels); sets the noise roughness only when it cannot
        be estimated from the data (fewer than 100 neighbouring pixels).
    tick0, u0 : int
        Absolute tick and detector pixel of ``residual[0, 0]``.
    pitch_mm, pixel_mm : float
        mm per tick along the belt and per detector pixel across (at the belt).
    return_field : bool
        Also return the z field (``info["z"]``, float32, shape (T, U)) for reports.
    **overrides
        Attributes of :class:`DetectorParams` by name (``false_alarm_rate=``, ``smooth_sigma_px=``,
        ``min_size_px=``, ``hysteresis=``, ``max_detections=``, ``n_orientations=``, ``along_px=``,
        ``across_px=``), replacing those of ``params``.

    Returns
    -------
    detections : list of Detection
    info : dict
        ``threshold`` (z), ``scale`` (the data-driven noise scale c),
        ``n_pixels`` searched, ``z_max``, ``roughness`` ((lam_t, lam_u) of the isotropic field).

    Raises
    ------
    ValueError
        When the three images differ in shape or are not 2-D, or a detector parameter is out of range
        (:class:`DetectorParams`).
    TypeError
        For a keyword that is not a detector parameter, or ``params`` of another type.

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

    Examples
    --------
    >>> import numpy as np
    >>> from foodvision.xray.detection import DetectorParams, detect_contaminants
    >>> rng = np.random.default_rng(0)
    >>> r = rng.normal(0.0, 0.02, (64, 64))
    >>> r[30:33, 30:33] += 0.2                       # a 3 x 3 px fragment
    >>> dets, info = detect_contaminants(r, np.full(r.shape, 0.02), np.ones(r.shape, bool),
    ...                                  DetectorParams(false_alarm_rate=0.01))
    >>> len(dets), round(dets[0].tick), round(dets[0].u)    # one detection, centred on the fragment
    (1, 31, 31)
    """
    if params is None:
        params = DetectorParams()
    elif not isinstance(params, DetectorParams):
        raise TypeError(f"params must be a DetectorParams, got {type(params).__name__}; build one with "
                        "foodvision.xray.detection.DetectorParams(false_alarm_rate=..., ...)")
    if overrides:
        unknown = sorted(set(overrides) - set(_PARAM_NAMES))
        if unknown:
            raise TypeError(f"detect_contaminants() got unexpected keyword argument(s) {unknown}; the detector "
                            f"parameters are {list(_PARAM_NAMES)}")
        params = dataclasses.replace(params, **overrides)
    p = params
    r = np.asarray(residual, np.float64)
    s = np.asarray(sigma, np.float64)
    v = np.asarray(valid, bool)
    if r.ndim != 2 or r.shape != s.shape or r.shape != v.shape:
        raise ValueError(f"residual, sigma and valid must be 2-D arrays of one shape, "
                         f"got {r.shape}, {s.shape}, {v.shape}")
    n = int(v.sum())
    info = {"threshold": float("nan"), "scale": float("nan"), "n_pixels": n, "z_max": float("nan"),
            "roughness": None}
    if n < 16:
        return [], info
    z = np.full(r.shape, -np.inf)
    lambdas, rot = [], []
    scale = float("nan")
    for i, (k, (sa, sb)) in enumerate(_kernels(p.smooth_sigma_px, p.n_orientations, p.along_px, p.across_px)):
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
                rot.append([lt, lu, orientation_roughness(p.along_px, p.across_px), 0])
        if i >= 1 and rot:
            rot[0][3] += 1
        z = np.maximum(z, zf)
    if not lambdas and not rot:
        return [], info
    z = np.where(v, z, 0.0)
    boundary = int((v & ~ndi.binary_erosion(v, border_value=0)).sum())
    t = euler_threshold(p.false_alarm_rate, n, boundary, lambdas, rotations=rot)
    info.update(threshold=t, scale=scale, z_max=float(z.max()))
    if return_field:
        info["z"] = z.astype(np.float32)
    seeds = z > t
    if not seeds.any():
        return [], info
    low = z > p.hysteresis * t
    lab, nlab = ndi.label(low, structure=np.ones((3, 3), bool))
    keep = np.unique(lab[seeds])
    keep = keep[keep > 0]
    dets = []
    objs = ndi.find_objects(lab)
    for k in keep:
        sl = objs[k - 1]
        m = lab[sl] == k
        area = int(m.sum())
        if area < p.min_size_px:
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
    return dets[:p.max_detections], info
