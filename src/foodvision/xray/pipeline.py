"""The streaming inspector: encoder ticks in, per-product accept/reject decisions out.

Per block of ticks (constant memory whatever the pass length):

1. X-ray lines flat-fielded to attenuation ``A = -ln(I/I0)``; a missing,
   all-zero or implausible line is flagged bad (the stream goes on).
2. Stripe rows per CCD column (the smart camera's profile, or the pipeline's
   own sub-pixel estimator on raw column windows) mapped through each
   camera's LUTs and fused into a range line D on the detector grid
   (:class:`foodvision.xray.range.RangeMapper`; occlusion gaps filled and
   flagged).  A camera frame that is missing only removes that camera's
   samples.  With a laser sheet off the beam plane, each camera column's
   samples are first resampled along the belt onto the X-ray line that sees
   the same belt point (the registration delay ``tick_offset``,
   :class:`foodvision.xray.range.SheetRegistration`; the X-ray lines wait the
   few ticks the largest offset needs).
3. Products are segmented along the belt: a product is a run of ticks with
   range (or attenuation) above the belt; its lines are buffered (at most
   ``max_object_ticks``) and, when it has passed, inspected as one image:
   its (D, A) pairs join the f_XL accumulator (robust, constant memory), f_XL
   is refitted, the compensated image ``A - f_XL(D)`` is searched
   (:func:`foodvision.xray.detection.detect_contaminants`), and the same
   detector runs on the uncompensated image against an X-ray-only background
   (the baseline).  A product with any detection, or with a bad line in it
   (fail-safe: it was not fully inspected), is rejected; every reject is
   appended to the hash-chained audit log with a reference to its image crop.

The pipeline never reads simulator truth; :mod:`foodvision.xray.evaluate`
scores its output against truth afterwards.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from foodvision.io.atomic import atomic_write_npz
from foodvision.xray.compensation import XLAccumulator, XLMapping, attenuation, compensate
from foodvision.xray.detection import detect_contaminants, fit_noise_model, xray_background
from foodvision.xray.range import UNKNOWN, RangeMapper, SheetRegistration
from foodvision.xray.stripe import METHODS

__all__ = ["InspectorConfig", "Inspector", "ProductResult"]


@dataclass
class InspectorConfig:
    """Parameters of the inspector (all have defaults; see ``docs/inspection.md``).

    Attributes
    ----------
    false_alarm_rate : float
        Nominal rate of noise-only detections per product (random-field
        threshold, see :func:`~foodvision.xray.detection.euler_threshold`); the
        default 1e-2 was chosen on the tuning pass (seed 100), see ``docs/inspection.md``.
        The observed rate of clean products rejected also counts range errors
        at rims and occlusion edges, which are not Gaussian noise
        (``docs/inspection.md``).
    min_size_px : int
        Smallest detection (pixels).
    smooth_sigma_px : float
        Matched-filter sigma (pixels).
    n_orientations : int
        Elongated matched filters for slivers besides the isotropic one (0: isotropic only, the
        default; the bank did not raise bone recall at equal false-positive rate on the tuning passes,
        ``docs/inspection.md``).
    along_px, across_px : float
        Sigmas (pixels) of the elongated filters along and across their long axis.
    hysteresis : float
        Region-growing fraction of the seed threshold.
    registration_px : float
        Range-to-X-ray misregistration (pixels) in the local noise model.
    psf_sigma_px : float or None
        Detector blur (pixels); None: estimated from the first four products.
    degree : int
        Degree of f_XL in D.
    object_mm : float
        Range above which a pixel is product (mm of path).
    object_attenuation : float
        Attenuation above which a pixel is product when the range is unknown (and for the baseline).
    end_gap_ticks : int
        Ticks without product that end a product.
    margin_ticks : int
        Ticks of context kept before and after a product.
    max_object_ticks : int
        Longest product buffered (then inspected in pieces).
    d_min_mm : float
        Rim exclusion: pixels with less meat than this are not searched.
    rim_px : int
        Rim exclusion: the product mask is eroded by this many pixels before searching
        (the range cannot follow the rim's steep flank, seen by no camera).
    baseline_median_px : int
        Window of the X-ray-only background (baseline).
    stripe_method : str
        Sub-pixel estimator for raw windows.
    stripe_min_peak : float
        Grey levels above background for a column to have a stripe.
    save_crops : {"rejects", "all", "none"}
        Which product crops are written.
    """

    false_alarm_rate: float = 1e-2
    min_size_px: int = 3
    smooth_sigma_px: float = 1.0
    n_orientations: int = 0
    along_px: float = 1.4
    across_px: float = 0.9
    hysteresis: float = 0.6
    registration_px: float = 0.5
    psf_sigma_px: float | None = None
    degree: int = 2
    object_mm: float = 1.0
    object_attenuation: float = 0.03
    end_gap_ticks: int = 5
    margin_ticks: int = 4
    max_object_ticks: int = 1500
    d_min_mm: float = 1.5
    rim_px: int = 2
    baseline_median_px: int = 15
    stripe_method: str = "cog"
    stripe_min_peak: float = 20.0
    stripe_background: float = 6.0
    save_crops: str = "rejects"

    def __post_init__(self) -> None:
        if not 0 < self.false_alarm_rate < 1:
            raise ValueError(f"false_alarm_rate must be in (0, 1), got {self.false_alarm_rate}")
        if self.stripe_method not in METHODS:
            raise ValueError(f"stripe_method must be one of {sorted(METHODS)}, got {self.stripe_method!r}")
        if self.save_crops not in ("rejects", "all", "none"):
            raise ValueError(f"save_crops must be 'rejects', 'all' or 'none', got {self.save_crops!r}")
        if isinstance(self.n_orientations, bool) or int(self.n_orientations) != self.n_orientations \
                or self.n_orientations < 0:
            raise ValueError(f"n_orientations must be an integer >= 0 (0: isotropic filter only), "
                             f"got {self.n_orientations!r}")
        for name in ("along_px", "across_px"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0 pixels (sigma of the elongated filters), "
                                 f"got {getattr(self, name)!r}")
        if int(self.max_object_ticks) < 16:
            raise ValueError(f"max_object_ticks must be >= 16, got {self.max_object_ticks}")


@dataclass
class ProductResult:
    """Inspection of one product (a fillet) as it left the beam."""

    index: int
    ticks: list
    u_range: list
    decision: str
    reasons: list
    detections: list
    baseline_detections: list
    baseline_decision: str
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


class Inspector:
    """Streaming thickness-compensated inspector.

    Parameters
    ----------
    mapper : RangeMapper
        LUTs of the calibrated rig.
    dark, bright : array_like, shape (n_pixels,)
        Flat-field references of the X-ray line.
    pitch_mm : float
        Encoder pitch (mm per tick).
    pixel_mm : float
        Detector pixel projected to the belt (mm), for sizes and positions.
    config : InspectorConfig, optional
    audit : foodvision.io.audit.AuditLog, optional
        Every reject is appended.
    crops_dir : path-like, optional
        Folder for product crops (``.npz``: A, D, residual, baseline, flags, and the detector's z
        field with its threshold); None: none saved.

    Examples
    --------
    ``for r in Inspector(...).run(source): ...`` -- see :meth:`run`.
    """

    def __init__(self, mapper: RangeMapper, dark, bright, *, pitch_mm: float = 0.4, pixel_mm: float = 0.368,
                 config: InspectorConfig | None = None, audit=None, crops_dir=None) -> None:
        if not isinstance(mapper, RangeMapper):
            raise TypeError(f"mapper must be a RangeMapper, got {type(mapper).__name__}")
        self.mapper = mapper
        self.dark = np.asarray(dark, np.float64)
        self.bright = np.asarray(bright, np.float64)
        n = int(mapper.n_pixels)
        if self.dark.shape != (n,) or self.bright.shape != (n,):
            raise ValueError(f"dark and bright must have shape ({n},), got {self.dark.shape} and {self.bright.shape}")
        if np.any(self.bright - self.dark <= 0):
            raise ValueError("bright reference must exceed dark at every pixel: re-acquire the flat-field references")
        self.n_pixels = n
        self.pitch_mm = float(pitch_mm)
        self.pixel_mm = float(pixel_mm)
        self.config = config or InspectorConfig()
        self.audit = audit
        self.crops_dir = Path(crops_dir) if crops_dir is not None else None
        self.acc = XLAccumulator()
        self.mapping: XLMapping | None = None
        self.psf_sigma_px = self.config.psf_sigma_px
        self._pre: deque = deque(maxlen=max(1, int(self.config.margin_ticks)))
        self._buf: list = []
        self._gap = 0
        self._n_products = 0
        self.ticks_seen = 0
        self.bad_ticks: list[int] = []
        self.seconds = 0.0
        self.mapping_history: list[list[float]] = []
        self._bands: dict = {}
        self._psf_scores = None
        self._psf_seen = 0
        # laser sheet off the beam plane: range samples registered with the X-ray lines (delay queue)
        self._reg = SheetRegistration(mapper) if mapper.tick_offsets else None
        self._xq_A: list = []
        self._xq_bad: list = []

    # ------------------------------------------------------------------ per block
    def _band(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Rows of each column of camera ``name`` that the LUTs map into the belt region."""
        if name not in self._bands:
            pos = self.mapper.luts[name][0]
            ok = np.isfinite(pos)
            H = pos.shape[0]
            idx = np.arange(H)[:, None]
            lo = np.where(ok.any(axis=0), np.where(ok, idx, H).min(axis=0), 0)
            hi = np.where(ok.any(axis=0), np.where(ok, idx, -1).max(axis=0), -1)
            self._bands[name] = (lo.astype(np.int64), hi.astype(np.int64))
        return self._bands[name]

    def _rows(self, block: dict) -> dict:
        cfg = self.config
        if block.get("profiles"):
            return {n: np.asarray(p[0], np.float64) for n, p in block["profiles"].items() if p is not None}
        if block.get("windows"):
            from foodvision.xray.stripe import detect_stripe_windows

            out = {}
            for n, w in block["windows"].items():
                if w is None:
                    continue
                rows, _ = detect_stripe_windows(w[0], w[1], method=cfg.stripe_method, min_peak=cfg.stripe_min_peak,
                                                background=cfg.stripe_background)
                out[n] = rows
            return out
        if block.get("frames"):
            from foodvision.xray.stripe import detect_stripe

            out = {}
            nt = int(block["k1"]) - int(block["k0"])
            for n, frames in block["frames"].items():
                if n not in self.mapper.luts:
                    continue
                W = self.mapper.luts[n][0].shape[1]
                rows = np.full((nt, W), np.nan)
                band = self._band(n)
                for i, fr in enumerate(frames):
                    if fr is None:
                        continue  # dropped frame: this camera gives no samples at this tick
                    try:
                        rows[i], _ = detect_stripe(fr, method=cfg.stripe_method, row_range=band,
                                                   min_peak=cfg.stripe_min_peak, background=cfg.stripe_background)
                    except (ValueError, TypeError):
                        continue  # corrupt frame: flagged through the missing samples
                out[n] = rows
            return out
        return {}

    def _xray(self, block: dict, nt: int) -> tuple[np.ndarray, np.ndarray]:
        xr = block.get("xray")
        bad = np.zeros(nt, bool)
        if xr is None:
            return np.full((nt, self.n_pixels), np.nan), ~bad
        xr = np.asarray(xr)
        if xr.shape != (nt, self.n_pixels):
            return np.full((nt, self.n_pixels), np.nan), ~bad
        A = attenuation(xr, self.dark, self.bright)
        T = np.exp(-A)
        implausible = (T > 1.3) | (T <= 1.5e-4) | ~np.isfinite(A)
        bad = implausible.mean(axis=1) > 0.2
        A[bad] = np.nan
        return A, bad

    def feed(self, block: dict) -> list[ProductResult]:
        """Process one block; return the products that finished in it.

        With a misaligned laser sheet (``mapper.tick_offsets``) the range
        samples are registered with the X-ray lines that see the same belt
        points (:class:`~foodvision.xray.range.SheetRegistration`): the X-ray
        lines then wait ``lead`` ticks for the CCD frames they need, so a
        block's last ``lead`` ticks are processed with the next block (or by
        :meth:`finish`).
        """
        t0 = time.perf_counter()
        k0, k1 = int(block["k0"]), int(block["k1"])
        nt = k1 - k0
        if nt <= 0:
            return []
        A, bad = self._xray(block, nt)
        done: list[ProductResult] = []
        if self._reg is None:
            try:
                rows = self._rows(block)
                D, flag = self.mapper.range_lines(rows) if rows else (None, None)
            except (ValueError, KeyError):
                D, flag = None, None
            done += self._segment(k0, A, bad, D, flag)
        else:
            if self._reg.expected_k0 is not None and self._reg.expected_k0 != k0:
                done += self._flush_registration()  # a gap in the stream: finish the pending ticks first
            try:
                rows = self._rows(block)
            except (ValueError, KeyError):
                rows = {}
            self._xq_A.append(A)
            self._xq_bad.append(bad)
            j0, D, flag = self._reg.push(k0, k1, rows)
            done += self._segment(j0, *self._take_xray(D.shape[0]), D, flag)
        self.ticks_seen += nt
        self.seconds += time.perf_counter() - t0
        return done

    def _take_xray(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The first ``n`` delayed X-ray lines (attenuation, bad flags) of the registration queue."""
        A = np.concatenate(self._xq_A) if len(self._xq_A) > 1 else self._xq_A[0]
        bad = np.concatenate(self._xq_bad) if len(self._xq_bad) > 1 else self._xq_bad[0]
        self._xq_A = [A[n:]]
        self._xq_bad = [bad[n:]]
        return A[:n], bad[:n]

    def _flush_registration(self) -> list[ProductResult]:
        if self._reg is None or self._reg.next_tick is None:
            return []
        j0, D, flag = self._reg.flush()
        out = self._segment(j0, *self._take_xray(D.shape[0]), D, flag) if self._xq_A else []
        self._xq_A, self._xq_bad = [], []
        return out

    def _segment(self, k0: int, A: np.ndarray, bad: np.ndarray, D, flag) -> list[ProductResult]:
        """Product segmentation of registered lines of ticks ``k0 ..`` (attenuation, bad flags, range)."""
        nt = A.shape[0]
        if nt == 0:
            return []
        if D is None:
            D = np.full((nt, self.n_pixels), np.nan)
            flag = np.full((nt, self.n_pixels), UNKNOWN, np.uint8)
        range_bad = (flag == UNKNOWN).all(axis=1)
        cfg = self.config
        prod_r = ((D > cfg.object_mm) & (flag != UNKNOWN)).sum(axis=1) >= 5
        prod_a = (np.nan_to_num(A) > cfg.object_attenuation * 3).sum(axis=1) >= 5
        product = prod_r | (prod_a & range_bad)
        done = []
        for i in range(nt):
            tick = k0 + i
            isbad = bool(bad[i] or range_bad[i])
            if isbad:
                self.bad_ticks.append(tick)
            row = (tick, A[i], D[i], flag[i], isbad)
            if product[i] or (isbad and self._buf):
                self._buf.append(row)
                self._gap = 0
                if len(self._buf) >= cfg.max_object_ticks:
                    done.append(self._finish_product())
            elif self._buf:
                self._buf.append(row)
                self._gap += 1
                if self._gap >= cfg.end_gap_ticks:
                    done.append(self._finish_product())
            else:
                self._pre.append(row)
        return done

    def finish(self) -> list[ProductResult]:
        """Inspect the ticks still pending (registration delay) and a product still in the buffer."""
        t0 = time.perf_counter()
        done = self._flush_registration()
        self.seconds += time.perf_counter() - t0
        if self._buf:
            done.append(self._finish_product())
        return done

    def run(self, source, progress=None, block: int = 256):
        """Inspect a whole source; yield each product's result as it leaves the beam.

        ``source`` has ``blocks(block)`` (:class:`~foodvision.xray.source.ProfileSegment`,
        :class:`~foodvision.xray.source.IterSource`) or is an iterable of
        ``TickData`` (the live twin, a frames recording).
        """
        from foodvision.xray.source import blocks_from_ticks

        it = source.blocks(block) if hasattr(source, "blocks") else blocks_from_ticks(source, self.n_pixels)
        for b in it:
            yield from self.feed(b)
            if progress is not None:
                progress(self.ticks_seen)
        yield from self.finish()

    # ------------------------------------------------------------------ per product
    _PSF_GRID = (0.0, 0.3, 0.45, 0.6, 0.75, 0.9, 1.2)
    _PSF_PRODUCTS = 4

    def _estimate_psf(self, A, D, valid) -> float:
        """Detector blur from the data: the sigma whose blurred pseudo X-ray leaves the smallest residual.

        The robust residual scale (MAD) of each candidate is accumulated over
        the first ``_PSF_PRODUCTS`` products (in the rims, where the blur
        matters, one product is a noisy judge); then the estimate is frozen.
        """
        if self._psf_scores is None:
            self._psf_scores = np.zeros(len(self._PSF_GRID))
        for i, s in enumerate(self._PSF_GRID):
            r = compensate(np.where(valid, A, 0.0), self.mapping, np.where(valid, D, 0.0), s)["log"][valid]
            if r.size:
                self._psf_scores[i] += np.median(np.abs(r - np.median(r))) ** 2 * r.size
        self._psf_seen += 1
        return float(self._PSF_GRID[int(np.argmin(self._psf_scores))])

    def _eroded(self, mask: np.ndarray) -> np.ndarray:
        from scipy.ndimage import binary_erosion

        r = int(self.config.rim_px)
        if r <= 0:
            return mask
        return binary_erosion(mask, structure=np.ones((2 * r + 1, 2 * r + 1), bool), border_value=0)

    def _finish_product(self) -> ProductResult:
        cfg = self.config
        rows = list(self._pre) + self._buf
        self._pre.clear()
        tail = self._buf[-cfg.margin_ticks:] if cfg.margin_ticks else []
        self._buf = []
        self._gap = 0
        for r in tail:
            self._pre.append(r)
        ticks = np.array([r[0] for r in rows])
        A = np.stack([r[1] for r in rows])
        D = np.stack([r[2] for r in rows])
        F = np.stack([r[3] for r in rows])
        bad = np.array([r[4] for r in rows])
        # columns of the product
        prodpix = ((D > cfg.object_mm) & (F != UNKNOWN)) | (np.nan_to_num(A) > 3 * cfg.object_attenuation)
        cols = np.nonzero(prodpix.any(axis=0))[0]
        if cols.size == 0:
            cols = np.arange(self.n_pixels)
        u0 = max(0, int(cols.min()) - 10)
        u1 = min(self.n_pixels, int(cols.max()) + 11)
        A = A[:, u0:u1]
        D = D[:, u0:u1]
        F = F[:, u0:u1]
        good = ~bad[:, None] & (F != UNKNOWN) & np.isfinite(A) & np.isfinite(D)
        # f_XL from the data itself (measured pixels only; robust to contaminants)
        self.acc.add(D, A, good & (F == 0))
        try:
            self.mapping = self.acc.fit(cfg.degree)
            self.mapping_history.append([float(c) for c in self.mapping.coef_])
        except ValueError:
            pass
        index = self._n_products
        self._n_products += 1
        reasons = []
        if bad.any():
            reasons.append("incomplete: bad line(s) in the product")
        dets, info, thr, zfield = [], {}, float("nan"), None
        Dz = np.where(good, D, 0.0)
        Az = np.where(good, A, 0.0)
        resid = np.zeros_like(Az)
        if self.mapping is not None:
            if self.config.psf_sigma_px is None and self._psf_seen < self._PSF_PRODUCTS:
                self.psf_sigma_px = self._estimate_psf(A, D, good & (D > cfg.d_min_mm))
            comp = compensate(Az, self.mapping, Dz, self.psf_sigma_px)
            resid = np.where(good, comp["log"], 0.0)
            inside = (D > cfg.object_mm) & (np.nan_to_num(A) > cfg.object_attenuation)  # range and X-ray agree
            valid = good & (D > cfg.d_min_mm) & self._eroded(inside)
            sig, nm = fit_noise_model(resid, np.exp(-comp["pseudo"]), valid, comp["pseudo"], cfg.registration_px)
            dets, info = detect_contaminants(resid, sig, valid, false_alarm_rate=cfg.false_alarm_rate,
                                             smooth_sigma_px=cfg.smooth_sigma_px,
                                             blur_sigma_px=self.psf_sigma_px or 0.0, min_size_px=cfg.min_size_px,
                                             hysteresis=cfg.hysteresis, tick0=int(ticks[0]), u0=u0,
                                             pitch_mm=self.pitch_mm, pixel_mm=self.pixel_mm,
                                             n_orientations=cfg.n_orientations, along_px=cfg.along_px,
                                             across_px=cfg.across_px, return_field=self.crops_dir is not None)
            zfield = info.pop("z", None)
            thr = info.get("threshold", float("nan"))
        else:
            reasons.append("no f_XL yet")
        if dets:
            reasons.append(f"{len(dets)} detection(s)")
        # baseline: the same detector, uncompensated, against an X-ray-only background
        mask_b = ~bad[:, None] & np.isfinite(A) & (np.nan_to_num(A) > cfg.object_attenuation)
        Ab = np.where(mask_b, A, 0.0)
        bg = xray_background(Ab, mask_b, cfg.baseline_median_px)
        rb = np.where(mask_b, Ab - bg, 0.0)
        vb = mask_b & self._eroded(mask_b)
        sig_b, _ = fit_noise_model(rb, np.exp(-bg), vb)
        dets_b, _ = detect_contaminants(rb, sig_b, vb, false_alarm_rate=cfg.false_alarm_rate,
                                        smooth_sigma_px=cfg.smooth_sigma_px, blur_sigma_px=self.psf_sigma_px or 0.0,
                                        min_size_px=cfg.min_size_px, hysteresis=cfg.hysteresis,
                                        tick0=int(ticks[0]), u0=u0, pitch_mm=self.pitch_mm, pixel_mm=self.pixel_mm,
                                        n_orientations=cfg.n_orientations, along_px=cfg.along_px,
                                        across_px=cfg.across_px)
        decision = "reject" if (dets or bad.any() or self.mapping is None) else "accept"
        decision_b = "reject" if (dets_b or bad.any()) else "accept"
        prod = (D > cfg.object_mm) & (F != UNKNOWN)
        n_prod = max(int(prod.sum()), 1)
        res = ProductResult(index=index, ticks=[int(ticks[0]), int(ticks[-1])], u_range=[u0, u1 - 1],
                            decision=decision, reasons=reasons, detections=dets, baseline_detections=dets_b,
                            baseline_decision=decision_b, bad_ticks=int(bad.sum()),
                            filled_fraction=float(((F == 1) & (D > cfg.object_mm)).sum() / n_prod),
                            unknown_fraction=float((F == UNKNOWN).mean()), threshold=thr,
                            info={"psf_sigma_px": self.psf_sigma_px, **{k: v for k, v in info.items()}})
        want_crop = self.crops_dir is not None and (cfg.save_crops == "all"
                                                    or (cfg.save_crops == "rejects" and decision == "reject"))
        if want_crop:
            self.crops_dir.mkdir(parents=True, exist_ok=True)
            extra = {"z": zfield.astype(np.float16), "threshold": thr} if zfield is not None else {}
            name = f"product_{index:05d}.npz"
            atomic_write_npz(self.crops_dir / name, dict(A=A.astype(np.float32), D=D.astype(np.float32),
                                                         residual=resid.astype(np.float32),
                                                         baseline=rb.astype(np.float32), flag=F,
                                                         tick0=int(ticks[0]), u0=u0, **extra), overwrite=True)
            res.crop = name
        if self.audit is not None and decision == "reject":
            self.audit.append({"event": "reject", "product": index, "tick": res.ticks,
                               "position_mm": {"along": [res.ticks[0] * self.pitch_mm, res.ticks[1] * self.pitch_mm],
                                               "across": [u0 * self.pixel_mm, (u1 - 1) * self.pixel_mm]},
                               "reasons": reasons, "detections": [d.to_dict() for d in dets],
                               "crop": res.crop})
        return res
