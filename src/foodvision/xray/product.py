"""One product (a fillet) after it has left the beam: its image, its inspection and the result.

:func:`product_image` stacks the buffered lines of a product and crops them to its columns;
:func:`inspect_product` is a pure function of that image, the current f_XL mapping, the detector blur
and the configuration: it compensates the image, runs the detector on it and, as the baseline, on the
uncompensated image against an X-ray-only background, and decides.  It returns a
:class:`ProductInspection`: the :class:`ProductResult` and the images a crop file keeps.  The streaming
:class:`~foodvision.xray.pipeline.Inspector` segments the products, learns f_XL and the blur from them,
and persists each inspection (crop file, audit log).

Decision: a product with any detection, with a bad line in it (fail-safe: it was not fully
inspected), or inspected before any f_XL could be fitted is rejected.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from foodvision.xray.compensation import XLMapping, compensate
from foodvision.xray.config import InspectorConfig
from foodvision.xray.detection import detect_contaminants, fit_noise_model, xray_background
from foodvision.xray.range import FILLED, UNKNOWN

__all__ = ["ProductImage", "ProductInspection", "ProductResult", "product_image", "inspect_product",
           "eroded"]

#: Detector pixels of context kept on each side of a product's columns.
COLUMN_MARGIN_PX = 10


@dataclass
class ProductResult:
    """Inspection of one product (a fillet) as it left the beam.

    Attributes
    ----------
    index : int
        Product number in the stream (0, 1, ...).
    ticks : list of 2 int
        First and last tick (absolute, inclusive).
    u_range : list of 2 int
        First and last detector pixel of the crop (inclusive).
    decision, baseline_decision : {"accept", "reject"}
        Of the compensated inspection and of the uncompensated baseline (``baseline_decision`` is
        None when the configuration turns the baseline off).
    reasons : list of str
        Why a product was rejected (empty when accepted).
    detections, baseline_detections : list of foodvision.xray.detection.Detection
    bad_ticks : int
        Bad lines (X-ray or range) in the product.
    filled_fraction : float
        Share of the product's pixels whose range was filled by interpolation.
    unknown_fraction : float
        Share of the crop's pixels of unknown range.
    threshold : float
        The detector's z threshold on the compensated image (NaN when not searched).
    crop : str or None
        File name of the crop in the crops folder, when one was written.
    info : dict
        The detector's diagnostics (``psf_sigma_px``, ``threshold``, ``scale``, ``n_pixels``, ``z_max``,
        ``roughness``).
    """

    index: int
    ticks: list
    u_range: list
    decision: str
    reasons: list
    detections: list
    baseline_detections: list
    baseline_decision: str | None
    bad_ticks: int
    filled_fraction: float
    unknown_fraction: float
    threshold: float
    crop: str | None = None
    info: dict = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "ticks": self.ticks, "u_range": self.u_range, "decision": self.decision,
                "reasons": self.reasons, "detections": [d.to_dict() for d in self.detections],
                "baseline_decision": self.baseline_decision,
                "baseline_detections": [d.to_dict() for d in self.baseline_detections],
                "bad_ticks": self.bad_ticks, "filled_fraction": round(self.filled_fraction, 4),
                "unknown_fraction": round(self.unknown_fraction, 4),
                "threshold": round(self.threshold, 3) if np.isfinite(self.threshold) else None,
                "crop": self.crop}


@dataclass(frozen=True, eq=False)
class ProductImage:
    """The lines of one product, cropped to its columns.

    Attributes
    ----------
    index : int
        Product number in the stream.
    ticks : ndarray of int, shape (T,)
        Absolute tick of each line.
    u0 : int
        Detector pixel of column 0 of the crop.
    attenuation : ndarray, shape (T, U)
        ``-ln(I / I0)`` of the X-ray lines (NaN on a bad line).
    range_mm : ndarray, shape (T, U)
        X-ray path length through the product from the range (mm; NaN where unknown).
    flags : ndarray of uint8, shape (T, U)
        Range flags (:data:`~foodvision.xray.range.MEASURED`, ``FILLED``, ``UNKNOWN``).
    bad : ndarray of bool, shape (T,)
        Lines flagged bad (X-ray line implausible or missing, or no range at all).
    """

    index: int
    ticks: np.ndarray
    u0: int
    attenuation: np.ndarray
    range_mm: np.ndarray
    flags: np.ndarray
    bad: np.ndarray

    @property
    def u1(self) -> int:
        """One past the last detector pixel of the crop."""
        return self.u0 + self.attenuation.shape[1]

    @property
    def good(self) -> np.ndarray:
        """Pixels with a good line, a known range and finite values, shape (T, U)."""
        A, D = self.attenuation, self.range_mm
        return ~self.bad[:, None] & (self.flags != UNKNOWN) & np.isfinite(A) & np.isfinite(D)


@dataclass(frozen=True, eq=False)
class ProductInspection:
    """What :func:`inspect_product` found: the result, and the images behind it for the crop file.

    Attributes
    ----------
    image : ProductImage
    result : ProductResult
    residual : ndarray, shape (T, U)
        Compensated image ``A - f_XL(D)`` over the good pixels (0 elsewhere, or everywhere without f_XL).
    baseline : ndarray, shape (T, U)
        Uncompensated residual against the X-ray-only background (zeros when the baseline is off).
    z : ndarray of float32, shape (T, U), or None
        The detector's z field on ``residual`` (when asked for and searched).
    threshold : float
        The detector's z threshold (NaN when not searched).
    """

    image: ProductImage
    result: ProductResult
    residual: np.ndarray
    baseline: np.ndarray
    z: np.ndarray | None
    threshold: float

    def crop_arrays(self) -> dict[str, Any]:
        """The arrays of the crop file ``product_<index>.npz``: A, D, residual, baseline, flag, tick0, u0
        (and z, threshold when the z field was computed)."""
        im = self.image
        extra = {"z": self.z.astype(np.float16), "threshold": self.threshold} if self.z is not None else {}
        return dict(A=im.attenuation.astype(np.float32), D=im.range_mm.astype(np.float32),
                    residual=self.residual.astype(np.float32), baseline=self.baseline.astype(np.float32),
                    flag=im.flags, tick0=int(im.ticks[0]), u0=im.u0, **extra)


def product_image(rows: list, index: int, n_pixels: int, config: InspectorConfig) -> ProductImage:
    """Stack a product's buffered lines and crop them to its columns (plus a margin of 10 pixels).

    Parameters
    ----------
    rows : list of (tick, A, D, flag, bad)
        One per line: absolute tick, attenuation (n_pixels,), range (n_pixels,) mm, range flags
        (n_pixels,) uint8, bad-line flag.
    index : int
        Product number.
    n_pixels : int
        Detector pixels.
    config : InspectorConfig
        ``object_mm`` and ``object_attenuation`` tell product pixels from the belt.

    Returns
    -------
    ProductImage
    """
    ticks = np.array([r[0] for r in rows])
    A = np.stack([r[1] for r in rows])
    D = np.stack([r[2] for r in rows])
    F = np.stack([r[3] for r in rows])
    bad = np.array([r[4] for r in rows])
    prodpix = ((D > config.object_mm) & (F != UNKNOWN)) | (np.nan_to_num(A) > 3 * config.object_attenuation)
    cols = np.nonzero(prodpix.any(axis=0))[0]
    if cols.size == 0:
        cols = np.arange(n_pixels)
    u0 = max(0, int(cols.min()) - COLUMN_MARGIN_PX)
    u1 = min(n_pixels, int(cols.max()) + COLUMN_MARGIN_PX + 1)
    return ProductImage(index=int(index), ticks=ticks, u0=u0, attenuation=A[:, u0:u1], range_mm=D[:, u0:u1],
                        flags=F[:, u0:u1], bad=bad)


def eroded(mask: np.ndarray, rim_px: int) -> np.ndarray:
    """``mask`` eroded by a square of half-width ``rim_px`` (pixels outside the image count as off)."""
    from scipy.ndimage import binary_erosion

    r = int(rim_px)
    if r <= 0:
        return mask
    return binary_erosion(mask, structure=np.ones((2 * r + 1, 2 * r + 1), bool), border_value=0)


def inspect_product(image: ProductImage, mapping: XLMapping | None, psf_sigma_px: float | None,
                    config: InspectorConfig, *, pitch_mm: float, pixel_mm: float,
                    return_field: bool = False) -> ProductInspection:
    """Inspect one product: compensate, detect, run the baseline, decide.  No state, no files.

    Parameters
    ----------
    image : ProductImage
    mapping : XLMapping or None
        The current f_XL (None: not fitted yet; the product is rejected, not searched).
    psf_sigma_px : float or None
        Detector blur (pixels) used by the compensation and the detector; None or 0: none.
    config : InspectorConfig
        Detector parameters (``config.detector``) and the masks' thresholds.
    pitch_mm, pixel_mm : float
        mm per tick along the belt and per detector pixel across (at the belt).
    return_field : bool
        Keep the detector's z field (for the crop file).

    Returns
    -------
    ProductInspection
    """
    cfg = config
    A, D, F, bad = image.attenuation, image.range_mm, image.flags, image.bad
    good = image.good
    tick0, u0 = int(image.ticks[0]), image.u0
    geometry = dict(blur_sigma_px=psf_sigma_px or 0.0, tick0=tick0, u0=u0, pitch_mm=pitch_mm, pixel_mm=pixel_mm)
    reasons = []
    if bad.any():
        reasons.append("incomplete: bad line(s) in the product")
    dets, info, thr, zfield = [], {}, float("nan"), None
    Dz = np.where(good, D, 0.0)
    Az = np.where(good, A, 0.0)
    resid = np.zeros_like(Az)
    if mapping is not None:
        comp = compensate(Az, mapping, Dz, psf_sigma_px)
        resid = np.where(good, comp["log"], 0.0)
        inside = (D > cfg.object_mm) & (np.nan_to_num(A) > cfg.object_attenuation)  # range and X-ray agree
        valid = good & (D > cfg.d_min_mm) & eroded(inside, cfg.rim_px)
        sig, _ = fit_noise_model(resid, np.exp(-comp["pseudo"]), valid, comp["pseudo"], cfg.registration_px)
        dets, info = detect_contaminants(resid, sig, valid, cfg.detector, return_field=return_field, **geometry)
        zfield = info.pop("z", None)
        thr = info.get("threshold", float("nan"))
    else:
        reasons.append("no f_XL yet")
    if dets:
        reasons.append(f"{len(dets)} detection(s)")
    decision = "reject" if (dets or bad.any() or mapping is None) else "accept"
    if cfg.baseline:
        # baseline: the same detector, uncompensated, against an X-ray-only background
        mask_b = ~bad[:, None] & np.isfinite(A) & (np.nan_to_num(A) > cfg.object_attenuation)
        Ab = np.where(mask_b, A, 0.0)
        bg = xray_background(Ab, mask_b, cfg.baseline_median_px)
        rb = np.where(mask_b, Ab - bg, 0.0)
        vb = mask_b & eroded(mask_b, cfg.rim_px)
        sig_b, _ = fit_noise_model(rb, np.exp(-bg), vb)
        dets_b, _ = detect_contaminants(rb, sig_b, vb, cfg.detector, **geometry)
        decision_b = "reject" if (dets_b or bad.any()) else "accept"
    else:
        rb, dets_b, decision_b = np.zeros_like(Az), [], None
    prod = (D > cfg.object_mm) & (F != UNKNOWN)
    n_prod = max(int(prod.sum()), 1)
    res = ProductResult(index=image.index, ticks=[tick0, int(image.ticks[-1])], u_range=[u0, image.u1 - 1],
                        decision=decision, reasons=reasons, detections=dets, baseline_detections=dets_b,
                        baseline_decision=decision_b, bad_ticks=int(bad.sum()),
                        filled_fraction=float(((F == FILLED) & (D > cfg.object_mm)).sum() / n_prod),
                        unknown_fraction=float((F == UNKNOWN).mean()), threshold=thr,
                        info={"psf_sigma_px": psf_sigma_px, **info})
    return ProductInspection(image=image, result=res, residual=resid, baseline=rb, z=zfield, threshold=thr)
