"""X-ray-only contaminant detection on ordinary grey images (no laser range, no calibration).

Usable on any line-scan or area X-ray image of a product on a belt: 8- or 16-bit TIFF, PNG or JPEG.

Method
------
1. Polarity (:func:`estimate_polarity`).  Displays differ: the raw detector signal is transmission-bright
   (open belt bright, bone dark); many machines show attenuation-bright images.  ``auto`` looks at the
   image's border ring: an X-ray image of a product on a belt has open belt around the product, which is
   the brightest part of a transmission display and the darkest of an attenuation display.  When the
   border does not differ from the centre (the product fills the frame) the heavier tail of the local
   residual decides (contaminants are a one-sided tail); when that is balanced too, the raw detector
   convention (``dark``) is assumed.  The image is then signed so that contaminants are positive.
2. Background (:func:`estimate_background`): a robust, edge-preserving estimate of the smoothly varying
   tissue.  A grey opening with a disk wider than the largest contaminant removes every positive structure
   narrower than it (fragments, needles); pixels standing out above it by ``k`` noise standard deviations
   (dilated) are outliers and replaced by the opening; a separable median of the rest (it keeps steps
   such as cut edges and the product's rim, which a Gaussian or polynomial fit would smear), lightly
   smoothed, is the background; outliers are found again against it and the median repeated.
3. Noise (:func:`local_noise`): the residual's robust (MAD) standard deviation in quantile bins of the
   background level (photon noise depends on the level), interpolated, plus a background-error term
   ``(edge_px |grad b|)^2`` at steep edges (the median's error grows with the background's slope).
4. Detection: the matched-filter and random-field machinery of the compensated path
   (:func:`foodvision.xray.detection.detect_contaminants`): an isotropic filter for compact fragments and
   an oriented bank for thin elongated bones, whitened by the noise, with the Euler-characteristic
   threshold (:func:`foodvision.xray.threshold.euler_threshold`) for ``false_alarm_rate`` expected
   noise-only detections per image.

The image's ``score`` is ``-log10`` of the expected number of noise-only excursions as strong as its
strongest statistic (``z_max``), from the same random-field tail: comparable across images of any size
and smoothness, and above ``-log10(false_alarm_rate)`` exactly when ``z_max`` exceeds the threshold (the tail
``t^p exp(-t^2 / 2)`` is scaled from the threshold, p = 1 for the isotropic field, 2 with the oriented bank).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage as ndi

from foodvision._validation import check_positive
from foodvision.xray.detection import DetectorParams, detect_contaminants
from foodvision.xray.threshold import check_false_alarm_rate

__all__ = [
    "XOnlyResult",
    "detect_xonly",
    "estimate_background",
    "estimate_polarity",
    "local_noise",
    "overlay",
    "read_grey",
]

_POLARITIES = ("auto", "bright", "dark")


@dataclass
class XOnlyResult:
    """Result of :func:`detect_xonly` on one image.

    Attributes
    ----------
    decision : str
        ``"accept"`` or ``"reject"`` (any detection rejects).
    score : float
        ``-log10`` of the expected noise-only excursions at the image's strongest statistic.
    detections : list of dict
        ``row``, ``col`` (centroid, px), ``x_mm``, ``y_mm``, ``size_mm``, ``area_px``, ``contrast``
        (peak residual, in the image's units after signing), ``contrast_rel`` (contrast over the local
        background level), ``score`` (peak z), ``bbox`` (row0, row1, col0, col1).
    polarity : str
        ``"bright"`` or ``"dark"``: the one used.
    threshold, z_max : float
    info : dict
        Polarity evidence, noise and roughness figures.
    """

    decision: str
    score: float
    detections: list
    polarity: str
    threshold: float
    z_max: float
    info: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"decision": self.decision, "score": round(self.score, 4), "detections": self.detections,
                "polarity": self.polarity, "threshold": round(self.threshold, 4), "z_max": round(self.z_max, 4)}


def read_grey(path) -> np.ndarray:
    """Read a grey image (TIFF, PNG, JPEG; 8 or 16 bit) as a 2-D array of its own dtype.

    Colour images are converted to grey (ITU-R 601 luma); a stack takes its first plane.

    Raises
    ------
    ValueError
        Naming the file when it cannot be read as a 2-D image.
    """
    p = str(path)
    try:
        if p.lower().endswith((".tif", ".tiff")):
            import tifffile

            img = np.asarray(tifffile.imread(p))
        else:
            from PIL import Image

            with Image.open(p) as im:
                img = np.asarray(im.convert("L") if im.mode in ("RGB", "RGBA", "P", "CMYK", "LA") else im)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, SyntaxError, EOFError, KeyError, IndexError) as exc:
        raise ValueError(f"image file {p!r} could not be read as a TIFF/PNG/JPEG image: {exc}") from None
    while img.ndim > 2 and img.shape[0] in (1,):
        img = img[0]
    if img.ndim == 3 and img.shape[-1] in (3, 4):
        img = (img[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])).astype(img.dtype)
    elif img.ndim == 3:
        img = img[0]
    if img.ndim != 2 or min(img.shape) < 16:
        raise ValueError(f"image file {p!r} must hold a 2-D grey image of at least 16 x 16 pixels, "
                         f"got shape {img.shape}")
    return img


def _as_image(image, name="image") -> np.ndarray:
    a = np.asarray(image)
    if a.ndim != 2 or min(a.shape) < 16:
        raise ValueError(f"{name} must be a 2-D grey image of at least 16 x 16 pixels, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
        raise ValueError(f"{name} must hold real numbers, got dtype {a.dtype}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds NaN or infinite values: replace them (e.g. by the belt level) first")
    return a


def estimate_polarity(image, border_frac: float = 0.05) -> tuple[str, dict]:
    """Whether contaminants are brighter (``"bright"``) or darker (``"dark"``) than tissue in ``image``.

    Parameters
    ----------
    image : array_like, shape (H, W)
    border_frac : float
        Width of the border ring, as a fraction of each side (0, 0.25].

    Returns
    -------
    polarity : str
    evidence : dict
        ``method`` (``"border"``, ``"tail"`` or ``"default"``) and its figures.

    Notes
    -----
    Open belt (or air) surrounds the product in an inspection image; with ``m_b`` the border ring's median,
    ``m_c`` the centre's and ``R`` the 1-99 % range, ``|m_b - m_c| > 0.15 R`` decides by the sign: a bright
    border is a transmission display (contaminants dark).  Otherwise the residual against a 15-pixel median
    decides by its heavier extreme tail (0.05 % quantiles, ratio > 1.25); otherwise ``"dark"``.
    """
    a = _as_image(image)
    if not 0 < border_frac <= 0.25:
        raise ValueError(f"border_frac must be in (0, 0.25], got {border_frac!r}")
    h, w = a.shape
    bh, bw = max(1, round(border_frac * h)), max(1, round(border_frac * w))
    ring = np.ones_like(a, bool)
    ring[bh:h - bh, bw:w - bw] = False
    p1, p99 = np.percentile(a, [1, 99])
    rng = max(float(p99 - p1), 1e-12)
    mb = float(np.median(a[ring]))
    mc = float(np.median(a[h // 4:h - h // 4, w // 4:w - w // 4]))
    ev = {"border_median": mb, "centre_median": mc, "range": rng}
    if abs(mb - mc) > 0.15 * rng:
        ev["method"] = "border"
        return ("dark" if mb > mc else "bright"), ev
    r = a - ndi.median_filter(a, size=15, mode="reflect")
    lo, med, hi = np.quantile(r, [5e-4, 0.5, 1 - 5e-4])
    up, down = float(hi - med), float(med - lo)
    ev.update(upper_tail=up, lower_tail=down)
    if up > 1.25 * down:
        ev["method"] = "tail"
        return "bright", ev
    if down > 1.25 * up:
        ev["method"] = "tail"
        return "dark", ev
    ev["method"] = "default"
    return "dark", ev


def _sep_median(a, size):
    b = ndi.median_filter(a, size=(1, size), mode="reflect")
    return ndi.median_filter(b, size=(size, 1), mode="reflect")


def _robust_sd(x) -> float:
    x = np.asarray(x, float)
    if x.size == 0:
        return float("nan")
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


def estimate_background(a, max_width_px: float = 8.0, window_px: int | None = None, k_sigma: float = 4.0,
                        iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Robust, edge-preserving background of a signed image (contaminants positive).

    Parameters
    ----------
    a : array_like, shape (H, W)
        Image signed so that contaminants are brighter than their surroundings.
    max_width_px : float
        Widest contaminant to remove (pixels): the opening's disk has this diameter plus one.
    window_px : int, optional
        Side of the median window (odd); default ``2 * max_width_px + 1`` rounded up to odd.
    k_sigma : float
        Outlier threshold in noise standard deviations.
    iterations : int
        Outlier / median rounds, >= 1.

    Returns
    -------
    background : ndarray, shape (H, W)
    outliers : ndarray of bool, shape (H, W)
        Pixels excluded from the last round (the contaminants' support and their margin).
    """
    a = _as_image(a, "a")
    check_positive(max_width_px, "max_width_px")
    check_positive(k_sigma, "k_sigma")
    if int(iterations) < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations!r}")
    rad = max(1, math.ceil(0.5 * max_width_px) + 1)
    win = int(window_px) if window_px is not None else 2 * math.ceil(max_width_px) + 1
    if win < 3:
        raise ValueError(f"window_px must be >= 3 pixels, got {window_px!r}")
    win += 1 - win % 2
    yy, xx = np.mgrid[-rad:rad + 1, -rad:rad + 1]
    disk = (yy * yy + xx * xx) <= rad * rad
    sm = ndi.gaussian_filter(a, 0.7, mode="reflect")
    bg = ndi.grey_opening(sm, footprint=disk, mode="reflect")
    # the opening of a noisy image sits below it (an erosion takes the noise's minimum): shift it by the local
    # median of the difference, which the few contaminant pixels do not move
    bg = bg + _sep_median(a - bg, win)
    out = np.zeros(a.shape, bool)
    for _ in range(int(iterations)):
        # seeds on the residual smoothed by a unit Gaussian (white noise sd x 1 / (2 sqrt(pi))), so that
        # isolated noise pixels do not seed; a seed's margin (2 px) takes the contaminant's blurred tails
        sd = local_noise(a, bg, out, edge_px=0.0) / (2.0 * math.sqrt(math.pi))
        rs = ndi.gaussian_filter(a - bg, 1.0, mode="reflect")
        out = ndi.binary_dilation(rs > k_sigma * sd, structure=np.ones((3, 3), bool), iterations=2)
        filled = np.where(out, bg, a)
        bg = ndi.gaussian_filter(_sep_median(filled, win), 1.0, mode="reflect")
    return bg, out


def local_noise(a, background, outliers=None, n_bins: int = 12, edge_px: float = 0.5) -> np.ndarray:
    """Per-pixel noise standard deviation of ``a - background``: MAD in bins of the background level.

    Parameters
    ----------
    a, background : array_like, shape (H, W)
    outliers : array_like of bool, optional
        Pixels left out of the estimate.
    n_bins : int
        Quantile bins of the background level.
    edge_px : float
        Background-error term ``edge_px * |grad background|`` added in quadrature (pixels).

    Returns
    -------
    ndarray, shape (H, W)
        > 0 where the level bin had noise; 0 where the image is flat (saturated / clipped).
    """
    a = _as_image(a, "a")
    b = _as_image(background, "background")
    if a.shape != b.shape:
        raise ValueError(f"a and background must have one shape, got {a.shape} and {b.shape}")
    keep = np.ones(a.shape, bool) if outliers is None else ~np.asarray(outliers, bool)
    r = a - b
    hp = r - ndi.gaussian_filter(np.where(keep, r, 0.0), 2.0) / np.maximum(
        ndi.gaussian_filter(keep.astype(float), 2.0), 1e-3)
    lv, hv = b[keep], hp[keep]
    step = max(1, lv.size // 400000)
    lv, hv = lv[::step], hv[::step]
    edges = np.unique(np.quantile(lv, np.linspace(0, 1, int(n_bins) + 1)))
    xs, ss = [], []
    for lo, hi in itertools.pairwise(edges):
        m = (lv >= lo) & (lv <= hi)
        if m.sum() < 50:
            continue
        xs.append(float(np.median(lv[m])))
        ss.append(_robust_sd(hv[m]) / math.sqrt(0.94))  # the 2-px local mean removes ~6 % of white variance
    if not xs:
        return np.full(a.shape, max(_robust_sd(hp), 1e-12))
    s = np.interp(b, np.array(xs), np.array(ss))
    gy, gx = np.gradient(b)
    return np.sqrt(s * s + (edge_px * np.hypot(gx, gy)) ** 2)


def _score(z_max: float, t: float, alpha: float, rotation: bool) -> float:
    """-log10 of the expected noise-only excursions above z_max, from the EC tail scaled from (t, alpha)."""
    if not math.isfinite(z_max) or not math.isfinite(t):
        return 0.0
    z = max(z_max, 1.0)
    p = 2.0 if rotation else 1.0
    log_ec = math.log(alpha) + p * math.log(z / t) - 0.5 * (z * z - t * t)
    return float(-log_ec / math.log(10.0))


def detect_xonly(image, pixel_mm: float = 0.4, polarity: str = "auto", false_alarm_rate: float = 1e-2,
                 max_width_mm: float = 4.0, fragment_sigma_mm: float = 0.6, needle_along_mm: float = 2.5,
                 needle_across_mm: float = 0.3, n_orientations: int = 8, min_size_px: int = 3,
                 edge_px: float = 1.0) -> XOnlyResult:
    """X-ray-only detection of compact fragments and thin elongated bones on a grey image.

    Parameters
    ----------
    image : array_like, shape (H, W)
        Grey image (any real dtype: 8/16-bit, float).
    pixel_mm : float
        Pixel size at the product (mm); sets the filter and background scales.
    polarity : {"auto", "bright", "dark"}
        Whether contaminants are brighter or darker than tissue; ``auto`` estimates it
        (:func:`estimate_polarity`).
    false_alarm_rate : float
        Expected noise-only detections per image, in (0, 1).
    max_width_mm : float
        Widest contaminant (mm) the background must not absorb.
    fragment_sigma_mm : float
        Sigma of the isotropic matched filter (mm).
    needle_along_mm, needle_across_mm : float
        Sigmas of the oriented filters along and across (mm); the across sigma is at least 0.6 px.
    n_orientations : int
        Orientations of the oriented bank (0: compact fragments only).
    min_size_px : int
        Smallest region kept.
    edge_px : float
        Background-error term at steep edges (:func:`local_noise`).

    Returns
    -------
    XOnlyResult

    Raises
    ------
    ValueError
        Naming the parameter when it is out of range.
    """
    px = check_positive(pixel_mm, "pixel_mm")
    if polarity not in _POLARITIES:
        raise ValueError(f"polarity must be one of {_POLARITIES}, got {polarity!r}")
    alpha = check_false_alarm_rate(false_alarm_rate)
    for name, v in (("max_width_mm", max_width_mm), ("fragment_sigma_mm", fragment_sigma_mm),
                    ("needle_along_mm", needle_along_mm), ("needle_across_mm", needle_across_mm)):
        check_positive(v, name)
    x = _as_image(image)
    info: dict = {}
    if polarity == "auto":
        polarity, ev = estimate_polarity(x)
        info["polarity_evidence"] = ev
    a = x if polarity == "bright" else -x
    # clipped pixels (saturated open beam, black level) carry no information
    lo, hi = x.min(), x.max()
    clipped = np.zeros(x.shape, bool)
    for level in (lo, hi):
        m = x == level
        if m.mean() > 0.01:
            clipped |= m
    bg, out = estimate_background(a, max_width_px=max_width_mm / px)
    sigma = local_noise(a, bg, out | clipped, edge_px=edge_px)
    valid = ~ndi.binary_dilation(clipped, iterations=2) & (sigma > 0)
    params = DetectorParams(false_alarm_rate=alpha, smooth_sigma_px=max(fragment_sigma_mm / px, 0.6),
                            min_size_px=min_size_px, n_orientations=n_orientations,
                            along_px=max(needle_along_mm / px, 1.0), across_px=max(needle_across_mm / px, 0.6))
    r = a - bg
    dets, dinfo = detect_contaminants(r, sigma, valid, params, pitch_mm=px, pixel_mm=px)
    level = np.abs(bg) + 1e-12
    rows = []
    for d in dets:
        i, j = round(d.tick), round(d.u)
        i, j = min(max(i, 0), x.shape[0] - 1), min(max(j, 0), x.shape[1] - 1)
        rows.append({"row": round(d.tick, 2), "col": round(d.u, 2), "x_mm": round(d.u * px, 3),
                     "y_mm": round(d.tick * px, 3), "size_mm": round(d.size_mm, 3), "area_px": d.area_px,
                     "contrast": round(d.contrast, 4), "contrast_rel": round(d.contrast / float(level[i, j]), 5),
                     "score": round(d.score, 3), "bbox": d.bbox})
    t, zmax = float(dinfo["threshold"]), float(dinfo["z_max"])
    info.update(n_pixels=dinfo["n_pixels"], roughness=dinfo["roughness"],
                noise_median=float(np.median(sigma[valid])) if valid.any() else float("nan"))
    return XOnlyResult(decision="reject" if rows else "accept", score=_score(zmax, t, alpha, n_orientations > 0),
                       detections=rows, polarity=polarity, threshold=t, z_max=zmax, info=info)


def overlay(image, result: XOnlyResult) -> np.ndarray:
    """RGB uint8 rendering of ``image`` (1-99.9 % stretched) with a red box around every detection."""
    x = _as_image(image)
    p0, p1 = np.percentile(x, [0.1, 99.9])
    g = np.clip((x - p0) / max(p1 - p0, 1e-12) * 255.0, 0, 255).astype(np.uint8)
    rgb = np.repeat(g[..., None], 3, axis=2)
    h, w = g.shape
    for d in result.detections:
        r0, r1, c0, c1 = d["bbox"]
        r0, c0 = max(r0 - 3, 0), max(c0 - 3, 0)
        r1, c1 = min(r1 + 3, h - 1), min(c1 + 3, w - 1)
        for rr in (r0, r1):
            rgb[rr, c0:c1 + 1] = (255, 0, 0)
        for cc in (c0, c1):
            rgb[r0:r1 + 1, cc] = (255, 0, 0)
    return rgb
