"""The real-time walnut sorter: line blocks in, fire commands and audited decisions out.

:class:`WalnutSorter` consumes the camera's stream of
:class:`~foodvision.sorter.stream.LineBlock` and, for every object it finds,

1. segments and stitches it across block boundaries
   (:class:`~foodvision.sorter.stream.StreamSegmenter`);
2. separates touching fragments (distance-transform watershed on objects of
   low solidity) and classifies each part on the model's selected features
   only (:func:`foodvision.texture.extract_batch` with
   ``features=model.feature_names``); a cluster is one rejectable object,
   rejected if any part is;
3. decides at the operating point chosen for a target shell recall from the
   model's out-of-fold ROC (:meth:`WalnutModel.threshold_for_shell_recall`);
   score >= threshold is shell;
4. **fails safe**: an object is rejected, with the reason logged, when it is
   too small to classify (``too_small``), longer than the longest fragment
   (``oversize``), touching fragments that the watershed cannot separate or
   a part larger in area than any single fragment (``cluster``), cut by a bad block or an encoder gap (``truncated``), when a
   feature cannot be computed or the classifier fails (``classifier_error``),
   or when its features lie far outside the training data
   (``out_of_distribution``: any standardised feature beyond ``ood_z``).  A
   bad block or a tick gap fires the whole bank over its ticks (``region``);
5. schedules ejection by encoder count (:class:`~foodvision.sorter.ejector.EjectorScheduler`);
6. appends one record per decision to a hash-chained audit log.

Timing model.  The sorter keeps a *virtual clock* on the camera's timestamps:
block ``i`` is available when its last line is acquired (``t_end_s``); its
processing starts when both it is available and the previous block is done,
and lasts the measured wall time of :meth:`WalnutSorter.process` (only the
sorter's own work; the source's rendering is not in it).  An object is
*detected* when segmentation of its block finishes and *decided* when the
block is done; the latency of an object is the decision time minus the
acquisition time of its last line.  Wall time is used only for these
measurements, never for ejection, which is by encoder count.

Late decisions (``late_policy``).  With ``"reject"`` (default, fail-safe) the
controller holds a provisional fire command for every detected object from
the moment it is detected, and an accept cancels it only if it arrives before
the command's open tick; so a decision that comes too late rejects the object
(reason ``late``).  With ``"accept"`` a late object passes.  An object
detected after its open tick cannot be ejected at all (``unejectable``).
All are counted.

References
----------
Jin, F. (2008), dissertation, section 5.5.4.
Beucher, S. and Meyer, F. (1993).  The morphological approach to segmentation:
the watershed transformation.  In: Mathematical Morphology in Image
Processing, 433-481 (the split of touching fragments).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from foodvision.io.audit import AuditLog
from foodvision.sorter.ejector import EjectorScheduler, FireCommand, NozzleBank, TickClock
from foodvision.sorter.stream import BadRegion, LineBlock, Segment, StreamSegmenter

__all__ = ["SorterConfig", "Decision", "WalnutSorter", "LatencyHistogram"]

_LATE_POLICIES = ("reject", "accept")


@dataclass(frozen=True)
class SorterConfig:
    """Parameters of :class:`WalnutSorter`.

    Parameters
    ----------
    target_shell_recall : float
        Operating point: the threshold whose out-of-fold shell recall on the
        model's training data is at least this (0.999: with a few hundred
        training shells, the lowest out-of-fold shell score).
    threshold : float or None
        An explicit decision threshold, overriding ``target_shell_recall``.
    reference_level : float or None
        Grey level the backlight is flat-fielded to; None takes the model's
        ``metadata["reference_level"]`` or 225 (the walnut generator's film).
    fg_threshold : float
        Foreground below this fraction of the backlight (0.9: ~7 noise sigma
        below the film, above the brightest translucent meat).
    speck_area_px : int
        Components smaller than this are sensor noise or dust (12 px = 0.5 mm^2).
    min_area_mm2 : float
        Objects (or parts) smaller than this are too small to classify
        reliably and rejected (12 mm^2, a 4 mm chip).
    max_object_mm : float
        Longest object along the belt; longer is a jam (``oversize``).
    max_single_area_mm2 : float
        An object (or part) larger than the largest single fragment is touching
        fragments that could not be separated: rejected (``cluster``), since a
        shell among them would be scored with the meat's texture.  507 mm^2:
        a 25 mm fragment (the feeder delivers 5-25 mm) is 491 mm^2, plus one
        pixel (0.2 mm) of blur all round its outline (16 mm^2).
    split_touching : bool
        Try to separate touching fragments (watershed) before classifying.
    solidity_split : float
        Objects with solidity (area / convex hull area) below this are taken
        for touching fragments (0.91: on the simulated line 99 % of single
        fragments are above 0.92 and 99 % of touching pairs below 0.91); they
        are split by a watershed, and rejected as ``cluster`` if they cannot be.
    late_policy : {"reject", "accept"}
    ood_z : float
        Doubt: reject when any standardised feature exceeds this in magnitude.
    audit_sync_blocks : int
        fsync the audit log every this many blocks (records are written to
        the operating system at every block, so a crash of the process loses
        nothing; the fsync, in a background thread off the critical path,
        bounds what a power failure can lose to these blocks).
    n_jobs : int
        Threads for feature extraction (a persistent pool; -1 = all cores).
    """

    target_shell_recall: float = 0.999
    threshold: float | None = None
    reference_level: float | None = None
    fg_threshold: float = 0.9
    speck_area_px: int = 12
    min_area_mm2: float = 12.0
    max_object_mm: float = 80.0
    max_single_area_mm2: float = 507.0
    split_touching: bool = True
    solidity_split: float = 0.91
    late_policy: str = "reject"
    ood_z: float = 10.0
    audit_sync_blocks: int = 8
    n_jobs: int = 1

    def __post_init__(self) -> None:
        if not 0 < self.target_shell_recall <= 1:
            raise ValueError(f"target_shell_recall must be in (0, 1], got {self.target_shell_recall!r}")
        if self.threshold is not None and not math.isfinite(float(self.threshold)):
            raise ValueError(f"threshold must be finite or None, got {self.threshold!r}")
        if self.late_policy not in _LATE_POLICIES:
            raise ValueError(f"late_policy must be one of {_LATE_POLICIES}, got {self.late_policy!r}")
        for name in ("min_area_mm2", "max_object_mm", "max_single_area_mm2", "ood_z"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.solidity_split <= 1:
            raise ValueError(f"solidity_split must be in (0, 1], got {self.solidity_split!r}")
        if not isinstance(self.n_jobs, (int, np.integer)) or self.n_jobs == 0:
            raise ValueError(f"n_jobs must be a non-zero integer (-1 = all cores), got {self.n_jobs!r}")
        if int(self.audit_sync_blocks) < 1:
            raise ValueError(f"audit_sync_blocks must be >= 1, got {self.audit_sync_blocks!r}")


@dataclass
class Decision:
    """The sorter's decision on one object (also its audit record)."""

    fragment_id: int
    tick0: int
    tick1: int
    col0: int
    col1: int
    centroid: tuple[float, float]
    area_px: int
    score: float | None
    decision: str            # "reject", "accept" or "unejectable" (detected after its open tick)
    reason: str              # "shell", "meat" or a fail-safe reason
    parts: int = 1
    part_scores: list[float] | None = None
    command: FireCommand | None = None
    latency_ms: float = 0.0
    late: bool = False
    flags: list[str] | None = None


class LatencyHistogram:
    """Constant-memory latency distribution (0.05 ms bins up to ``max_ms``; larger values in the last bin)."""

    def __init__(self, max_ms: float = 2000.0, bin_ms: float = 0.05) -> None:
        self.bin_ms = float(bin_ms)
        self.counts = np.zeros(int(max_ms / bin_ms) + 1, np.int64)
        self.max_seen = 0.0

    def add(self, ms: float) -> None:
        if not math.isfinite(ms):
            return
        self.counts[min(int(max(ms, 0.0) / self.bin_ms), self.counts.size - 1)] += 1
        self.max_seen = max(self.max_seen, ms)

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def quantile(self, q: float) -> float:
        """Upper edge of the bin holding the ``q`` quantile (ms); NaN if empty."""
        n = self.n
        if n == 0:
            return float("nan")
        k = int(np.searchsorted(np.cumsum(self.counts), math.ceil(q * n)))
        return min((k + 1) * self.bin_ms, self.max_seen)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill the holes of a boolean mask (background not 4-connected to the border), like
    ``scipy.ndimage.binary_fill_holes`` but with one OpenCV flood fill.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    pad = cv2.copyMakeBorder(m, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    ff = np.zeros((pad.shape[0] + 2, pad.shape[1] + 2), np.uint8)
    cv2.floodFill(pad, ff, (0, 0), 2, flags=4)
    return (pad[1:-1, 1:-1] != 2)


def _solidity(mask: np.ndarray) -> float:
    cnts, _ = cv2.findContours(mask.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not cnts:
        return 1.0
    hull = cv2.convexHull(np.concatenate(cnts))
    ha = cv2.contourArea(hull)
    return float(mask.sum()) / ha if ha > 0 else 1.0


def split_touching(mask: np.ndarray, min_distance_px: float) -> np.ndarray:
    """Split a mask of touching fragments by a watershed of its distance transform.

    Markers are the maxima of the distance transform within ``min_distance_px``
    (grey dilation with a square of that half-width) that are at least half as
    deep as the deepest; the parts are the watershed basins of the inverted
    distance transform from those markers, inside the mask
    (:func:`skimage.segmentation.watershed`).

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    min_distance_px : float
        Minimum distance between fragment centres, pixels.

    Returns
    -------
    labels : ndarray of int32, shape (H, W)
        0 outside, 1..n the parts (n = 1 when no split was found).
    """
    m8 = np.ascontiguousarray(mask, dtype=np.uint8)
    dist = cv2.distanceTransform(m8, cv2.DIST_L2, 5)
    size = max(3, int(2 * min_distance_px) | 1)
    dil = cv2.dilate(dist, np.ones((size, size), np.uint8))
    peaks = ((dist >= dil) & (dist >= 0.5 * float(dist.max())) & mask).astype(np.uint8)
    n, markers = cv2.connectedComponents(peaks, connectivity=8, ltype=cv2.CV_32S)
    if n <= 2:
        return mask.astype(np.int32)
    from skimage.segmentation import watershed

    return watershed(-dist, markers, mask=mask).astype(np.int32)


class _AuditSyncer:
    """fsync an audit log from a background thread, off the sorter's critical path.

    The log's records are written (to the operating system) at every block by
    :meth:`AuditLog.extend`; this thread makes them durable with ``fsync`` on
    its own descriptor of the same file (``fsync`` applies to the file, not
    to the descriptor), when asked, so the sorter never waits for the disk.
    Requests coalesce; :meth:`close` waits for the thread and syncs once more.
    """

    def __init__(self, path: Any) -> None:
        import os
        import threading

        self._os = os
        self._fd = os.open(str(path), os.O_WRONLY | os.O_APPEND)
        self._event = threading.Event()
        self._stop = False
        self.syncs = 0
        self._thread = threading.Thread(target=self._run, name="audit-fsync", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            self._event.wait()
            self._event.clear()
            if self._fd >= 0:
                self._os.fsync(self._fd)
                self.syncs += 1
            if self._stop:
                return

    def request(self) -> None:
        self._event.set()

    def close(self) -> None:
        self._stop = True
        self._event.set()
        self._thread.join()
        self._os.close(self._fd)
        self._fd = -1


class WalnutSorter:
    """Streaming shell/meat sorter with fail-safe, encoder-timed ejection and audit.

    Parameters
    ----------
    model : foodvision.walnut.model.WalnutModel
        Trained model (selected features, scaler, SVM, out-of-fold ROC).
    bank : NozzleBank
        Nozzle geometry and nominal valve latency of the machine.
    nominal_ticks_per_s : float
        Nominal line rate, used until the encoder has been measured.
    mm_per_px : float
        Pixel size (and belt travel per tick), mm.
    config : SorterConfig, optional
    audit : AuditLog, optional
        Where every decision is appended (None: not logged; a sorter on a real
        line should always log).

    Attributes
    ----------
    threshold_ : float
        Decision threshold in use (score >= threshold_ is shell).
    stats : dict
        Running counters (objects, rejects by reason, late, region rejects...).
    latency : LatencyHistogram
    recent_rejects : deque of Decision
        The last few rejects (for a live view).
    """

    def __init__(self, model: Any, bank: NozzleBank, *, nominal_ticks_per_s: float, mm_per_px: float = 0.2,
                 config: SorterConfig | None = None, audit: AuditLog | None = None) -> None:
        for attr in ("feature_names", "decision_function_features", "scaler", "sha256"):
            if not hasattr(model, attr):
                raise TypeError(f"model must be a foodvision WalnutModel (missing '{attr}'), got {type(model).__name__}")
        if not isinstance(bank, NozzleBank):
            raise TypeError(f"bank must be a NozzleBank, got {type(bank).__name__}")
        self.model = model
        self.bank = bank
        self.config = config or SorterConfig()
        self.mm_per_px = float(mm_per_px)
        if abs(getattr(model, "mm_per_px", self.mm_per_px) - self.mm_per_px) > 1e-9:
            raise ValueError(f"model was trained at {model.mm_per_px} mm/px but the line images at {self.mm_per_px} "
                             "mm/px: texture features are not scale invariant; train a model at the line's resolution")
        c = self.config
        ref = c.reference_level if c.reference_level is not None else \
            float(getattr(model, "metadata", {}).get("reference_level", 225.0))
        self.reference_level = ref
        self.segmenter = StreamSegmenter(bank.width_px, reference_level=ref, threshold=c.fg_threshold,
                                         min_area=c.speck_area_px,
                                         max_object_lines=int(round(c.max_object_mm / self.mm_per_px)))
        self.scheduler = EjectorScheduler(bank)
        self.clock = TickClock(nominal_ticks_per_s)
        self.audit = audit
        self._pool = None
        if int(self.config.n_jobs) != 1:
            import os
            from concurrent.futures import ThreadPoolExecutor

            nj = int(self.config.n_jobs)
            self._n_workers = max(1, (os.cpu_count() or 1) + 1 + nj if nj < 0 else nj)
            self._pool = ThreadPoolExecutor(max_workers=self._n_workers, thread_name_prefix="sorter-features")
        self._syncer = _AuditSyncer(audit.path) if audit is not None and hasattr(audit, "path") else None
        self.model_sha256 = model.sha256
        self.feature_names = list(model.feature_names)
        if c.threshold is not None:
            self.threshold_ = float(c.threshold)
        else:
            self.threshold_ = float(model.threshold_for_shell_recall(c.target_shell_recall))
        self.min_area_px = int(math.ceil(c.min_area_mm2 / self.mm_per_px ** 2))
        self.max_single_area_px = int(c.max_single_area_mm2 / self.mm_per_px ** 2)
        self._svm = self._compile_svm()
        self._next_id = 0
        self._busy_until = -math.inf      # virtual time at which the previous block was done
        self.processing_seconds = 0.0
        self.blocks = 0
        self.latency = LatencyHistogram()
        self.recent_rejects: deque[Decision] = deque(maxlen=12)
        self.stats: dict[str, int] = {"objects": 0, "accepted": 0, "rejected": 0, "late": 0, "unejectable": 0,
                                      "region_rejects": 0, "bad_regions": 0, "parts": 0, "split_objects": 0}
        self.reject_reasons: dict[str, int] = {}
        self.decisions_logged = 0
        #: the decisions of the last block processed (for after-the-fact accounting and live views)
        self.last_decisions: list[Decision] = []
        #: wall seconds per stage (segment, parts, classify, audit; the rest is scheduling and bookkeeping)
        self.stage_seconds = {"segment": 0.0, "parts": 0.0, "classify": 0.0, "audit": 0.0}
        if self.audit is not None:
            self.audit.append({"type": "run_start", "model_sha256": self.model_sha256,
                               "features": self.feature_names, "threshold": self.threshold_,
                               "target_shell_recall": c.target_shell_recall, "config": asdict(c),
                               "bank": bank.to_dict(), "reference_level": ref, "mm_per_px": self.mm_per_px})

    def warmup(self, freeze_gc: bool = True) -> float:
        """Get ready before the belt starts; return the seconds it took.

        Runs the whole chain once on synthetic blocks (a bare belt and two
        touching discs) so that compiled kernels and lazy imports are loaded;
        the sorter's own state, counters and audit log are untouched.  With
        ``freeze_gc`` the process's objects so far (modules, models: several
        hundred thousand) are moved out of the cyclic garbage collector's
        reach (:func:`gc.freeze`): otherwise a full collection traverses them
        all and stalls one block by ~80 ms, long enough to make decisions late.
        """
        t0 = time.perf_counter()
        tmp = WalnutSorter(self.model, self.bank, nominal_ticks_per_s=self.clock.rate, mm_per_px=self.mm_per_px,
                           config=self.config, audit=None)
        W = self.bank.width_px
        rng = np.random.default_rng(0)
        img = np.clip(self.reference_level + rng.normal(0, 2, (256, W)), 0, 255).astype(np.uint8)
        cv2.circle(img, (W // 2, 100), 40, int(0.4 * self.reference_level), -1)      # crosses a block boundary
        cv2.circle(img, (W // 2 + 79, 100), 40, int(0.5 * self.reference_level), -1)  # touching: the split path
        for k in range(2):
            tmp.process(LineBlock(128 * k, img[128 * k:128 * (k + 1)], (128 * k + 127) / self.clock.rate, k))
        tmp.finish()
        from foodvision.sorter import _kernels

        for dt in (np.uint16, np.int32):      # both label widths the segmenter may use
            lab = np.zeros((2, 2), dt)
            _kernels.component_stats(lab, 1)
            _kernels.boundary_pairs(lab[0], np.full(2, -1, np.int64), np.zeros((6, 2), np.int64))
        if freeze_gc:
            import gc

            gc.collect()
            gc.freeze()
        return time.perf_counter() - t0

    # ------------------------------------------------------------------ classification
    def _classify(self, crops: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, list[str]]:
        """Scores of parts (NaN where failed) and a fail-safe reason per part ('' if fine)."""
        n = len(crops)
        scores = np.full(n, np.nan)
        reasons = [""] * n
        if n == 0:
            return scores, reasons
        from foodvision.texture import extract_batch

        try:
            images, masks = [c[0] for c in crops], [c[1] for c in crops]
            if self._pool is not None and n > 1:
                # a persistent pool (the texture kernels release the GIL): one chunk per thread
                k = self._n_workers
                cuts = np.linspace(0, n, min(k, n) + 1).astype(int)
                futs = [self._pool.submit(extract_batch, images[a:b], masks[a:b], self.feature_names, 1,
                                          errors="nan") for a, b in zip(cuts[:-1], cuts[1:])]
                F = np.concatenate([f.result() for f in futs])
            else:
                F = extract_batch(images, masks, features=self.feature_names, n_jobs=1, errors="nan")
        except Exception as exc:  # noqa: BLE001 - any failure of the feature code fails safe
            return scores, [f"classifier_error: features: {exc}"] * n
        ok = np.isfinite(F).all(axis=1)
        for i in np.flatnonzero(~ok):
            reasons[i] = "classifier_error: feature not computable"
        if ok.any():
            try:
                s, zmax = self._decision(F[ok])
            except Exception as exc:  # noqa: BLE001
                for i in np.flatnonzero(ok):
                    reasons[i] = f"classifier_error: {type(exc).__name__}: {exc}"
                return scores, reasons
            idx = np.flatnonzero(ok)
            scores[idx] = s
            far = zmax > self.config.ood_z
            for j, i in enumerate(idx):
                if not np.isfinite(s[j]):
                    reasons[i] = "classifier_error: non-finite score"
                elif far[j]:
                    reasons[i] = "out_of_distribution"
        return scores, reasons

    def _compile_svm(self) -> tuple | None:
        """Arrays of a binary RBF SVC for the compiled decision function, if the model has one and it
        reproduces the model's own decision function; else None (the model's method is used)."""
        try:
            svc, sc = self.model.svc, self.model.scaler
            if svc.kernel != "rbf" or list(svc.classes_) != [0, 1]:
                return None
            arrs = (np.ascontiguousarray(sc.mean_, np.float64), np.ascontiguousarray(sc.scale_, np.float64),
                    np.ascontiguousarray(svc.support_vectors_, np.float64),
                    np.ascontiguousarray(svc.dual_coef_[0], np.float64), float(svc.intercept_[0]), float(svc._gamma))
            probe = arrs[2][:8] * arrs[1] + arrs[0]           # support vectors back in feature units
            probe = np.vstack([probe, arrs[0][None, :]])
            ref = np.asarray(self.model.decision_function_features(probe), np.float64)
            out, zm = np.empty(len(probe)), np.empty(len(probe))
            from foodvision.sorter import _kernels

            _kernels.rbf_decision(probe, *arrs, out, zm)
            if not np.allclose(out, ref, rtol=1e-9, atol=1e-9):
                return None
            return arrs
        except Exception:  # noqa: BLE001 - any doubt: use the model's own method
            return None

    def _decision(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decision values and max |standardised feature| of feature rows."""
        if self._svm is not None:
            from foodvision.sorter import _kernels

            out, zm = np.empty(len(F)), np.empty(len(F))
            _kernels.rbf_decision(np.ascontiguousarray(F, np.float64), *self._svm, out, zm)
            return out, zm
        z = self.model.scaler.transform(F)
        return np.asarray(self.model.decision_function_features(F), np.float64), np.abs(z).max(axis=1)

    def _parts(self, seg: Segment) -> tuple[list[np.ndarray], bool]:
        """Masks (in the crop frame) of the parts of an object to classify, and whether it is a
        cluster of touching fragments that could not be separated."""
        mask = fill_holes(seg.mask)
        seg.mask = mask
        c = self.config
        if mask.sum() >= 2 * self.min_area_px and _solidity(mask) < c.solidity_split:
            if not c.split_touching:
                return [mask], True
            lab = split_touching(mask, min_distance_px=0.5 * math.sqrt(self.min_area_px * 4 / math.pi) + 2)
            n = int(lab.max())
            if n > 1:
                return [lab == k for k in range(1, n + 1)], False
            return [mask], True
        return [mask], False

    # ------------------------------------------------------------------ main loop
    def _tick_at(self, t_s: float, block: LineBlock) -> float:
        return block.tick1 + (t_s - block.t_end_s) * self.clock.rate

    def process(self, block: LineBlock) -> list[FireCommand]:
        """Process one block; return the fire commands it produced.

        A malformed block never raises: it becomes a bad region (the whole
        bank fires over its ticks) and processing goes on.

        Parameters
        ----------
        block : LineBlock

        Returns
        -------
        list of FireCommand
            Commands for the ejector controller; each has ``issued_tick`` (the
            virtual encoder count at which it was sent) and is ``late`` if that
            is after its open tick.
        """
        w0 = time.perf_counter()
        self.last_decisions = []
        if not isinstance(block, LineBlock) or not isinstance(block.tick0, (int, np.integer)):
            # no encoder count: the block cannot be placed on the belt; the next good block's
            # tick gap covers its lines (whole bank fired over them)
            self.stats["unplaced_blocks"] = self.stats.get("unplaced_blocks", 0) + 1
            self.processing_seconds += time.perf_counter() - w0
            return []
        try:
            t_ok = math.isfinite(float(block.t_end_s))
        except (TypeError, ValueError):
            t_ok = False
        if not t_ok:
            # a missing timestamp does not spoil the image: extrapolate it from the encoder
            t_est = self.clock.time_at(block.tick1)
            if not math.isfinite(t_est):
                t_est = block.tick1 / self.clock.rate
            block = LineBlock(block.tick0, block.image, t_est, block.index)
            self.stats["timestamps_extrapolated"] = self.stats.get("timestamps_extrapolated", 0) + 1
        rate = self.clock.update(block.tick1, float(block.t_end_s)) if t_ok else self.clock.rate
        try:
            segments, bad = self.segmenter.push(block)
        except Exception as exc:  # noqa: BLE001 - a block that breaks segmentation is a bad block
            n = max(int(np.shape(block.image)[0]) if np.ndim(block.image) else 1, 1)
            segments = self.segmenter.flush()
            self.segmenter.next_tick = int(block.tick0) + n
            bad = [BadRegion(int(block.tick0), int(block.tick0) + n - 1, f"bad_block: {type(exc).__name__}: {exc}")]
        w_seg = time.perf_counter()
        decisions, commands = self._decide(segments, bad, block, w0, w_seg, rate)
        w1 = time.perf_counter()
        self._finish_block(decisions, w1 - w0)
        self.processing_seconds += time.perf_counter() - w0
        return commands

    def finish(self, block: LineBlock | None = None) -> list[FireCommand]:
        """End of stream: decide the objects still open (they are ``truncated`` and rejected)."""
        w0 = time.perf_counter()
        segments = self.segmenter.flush()
        ref = block or LineBlock(self.segmenter.next_tick or 0, np.zeros((1, self.bank.width_px), np.uint8),
                                 self._busy_until if np.isfinite(self._busy_until) else 0.0)
        decisions, commands = self._decide(segments, [], ref, w0, time.perf_counter(), self.clock.rate)
        self._finish_block(decisions, time.perf_counter() - w0)
        self.processing_seconds += time.perf_counter() - w0
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        if self.audit is not None:
            self.audit.append({"type": "run_end", "stats": dict(self.stats), "reject_reasons": dict(self.reject_reasons),
                               "decisions_logged": self.decisions_logged})
            if self._syncer is not None:
                self._syncer.close()
                self._syncer = None
            self.audit.flush()
        return commands

    def _decide(self, segments: list[Segment], bad: list[BadRegion], block: LineBlock, w0: float, w_seg: float,
                rate: float) -> tuple[list[Decision], list[FireCommand]]:
        c = self.config
        # -- parts to classify
        crops: list[tuple[np.ndarray, np.ndarray]] = []
        owners: list[int] = []
        pre: list[str] = []
        for i, seg in enumerate(segments):
            reason = ""
            if "oversize" in seg.flags:
                reason = "oversize"
            elif "truncated" in seg.flags:
                reason = "truncated"
            elif seg.area < self.min_area_px:
                reason = "too_small"
            pre.append(reason)
            if reason:
                continue
            parts, unsplit = self._parts(seg)
            if len(parts) > 1:
                self.stats["split_objects"] += 1
            if unsplit:
                pre[i] = "cluster"         # touching fragments that could not be separated
                continue
            for pm in parts:
                a = int(pm.sum())
                if a < self.min_area_px:
                    pre[i] = "too_small"   # a piece of a cluster too small to classify: reject the cluster
                    break
                if a > self.max_single_area_px:
                    pre[i] = "cluster"     # touching fragments that could not be separated
                    break
            if pre[i]:
                continue
            for pm in parts:
                crops.append((seg.image, pm))
                owners.append(i)
        w_parts = time.perf_counter()
        scores, reasons = self._classify(crops)
        self.stats["parts"] += len(crops)
        w_done = time.perf_counter()
        self.stage_seconds["segment"] += w_seg - w0
        self.stage_seconds["parts"] += w_parts - w_seg
        self.stage_seconds["classify"] += w_done - w_parts
        # -- virtual times (camera clock) of detection and decision
        start = max(block.t_end_s if np.isfinite(block.t_end_s) else self._busy_until, self._busy_until)
        t_detect = start + (w_seg - w0)
        t_decide = start + (w_done - w0)
        k_detect, k_decide = self._tick_at(t_detect, block), self._tick_at(t_decide, block)
        decisions: list[Decision] = []
        commands: list[FireCommand] = []
        by_owner: dict[int, list[int]] = {}
        for j, o in enumerate(owners):
            by_owner.setdefault(o, []).append(j)
        for i, seg in enumerate(segments):
            fid = self._next_id
            self._next_id += 1
            js = by_owner.get(i, [])
            part_scores = [float(scores[j]) for j in js]
            fail = pre[i] or next((reasons[j] for j in js if reasons[j]), "")
            finite = [s for s in part_scores if math.isfinite(s)]
            score = max(finite) if finite else None
            if fail:
                verdict, why = "reject", fail
            elif score is not None and score >= self.threshold_:
                verdict, why = "reject", "shell"
            else:
                verdict, why = "accept", "meat"
            cmd = self.scheduler.command(fid, seg.tick0, seg.tick1, seg.col0, seg.col1, ticks_per_s=rate,
                                         issued_tick=k_decide, reason=why)
            late = k_decide > cmd.open_tick
            out_cmd = None
            if late:
                self.stats["late"] += 1
                if k_detect > cmd.open_tick:
                    # even the provisional command could not be sent in time
                    self.stats["unejectable"] += 1
                    verdict = "unejectable"      # the classifier's verdict stays in the reason
                elif c.late_policy == "reject":
                    out_cmd = FireCommand(fid, cmd.nozzle0, cmd.nozzle1, cmd.open_tick, cmd.close_tick, k_detect,
                                          "late" if why == "meat" else why)
                    verdict, why = "reject", "late" if why == "meat" else why
                else:
                    if verdict == "reject":
                        verdict, why = "accept", f"late ({why})"
            elif verdict == "reject":
                out_cmd = cmd
            if out_cmd is not None:
                commands.append(out_cmd)
            t_last = block.t_end_s - (block.tick1 - seg.tick1) / rate
            lat_ms = (t_decide - t_last) * 1e3
            self.latency.add(lat_ms)
            d = Decision(fid, seg.tick0, seg.tick1, seg.col0, seg.col1, seg.centroid, seg.area, score, verdict, why,
                         max(1, len(js)), part_scores if len(js) > 1 else None, out_cmd, lat_ms, late,
                         list(seg.flags))
            decisions.append(d)
        for br in bad:
            self.stats["bad_regions"] += 1
            cmd = self.scheduler.region(br.tick0, br.tick1, ticks_per_s=rate, issued_tick=k_detect,
                                        reason=f"region: {br.reason}")
            if cmd.late:
                self.stats["unejectable"] += 1
            else:
                commands.append(cmd)
                self.stats["region_rejects"] += 1
            self._log_region(br, cmd)
        self._busy_until = t_decide
        return decisions, commands

    def _log_region(self, br: BadRegion, cmd: FireCommand) -> None:
        if self.audit is None:
            return
        self.audit.append({"type": "region_reject", "tick0": br.tick0, "tick1": br.tick1, "reason": br.reason,
                           "decision": "reject" if not cmd.late else "unejectable",
                           "nozzles": [cmd.nozzle0, cmd.nozzle1], "open_tick": cmd.open_tick,
                           "close_tick": cmd.close_tick, "model_sha256": self.model_sha256})

    def _finish_block(self, decisions: list[Decision], _dt: float) -> None:
        self.blocks += 1
        self.last_decisions = decisions
        recs = []
        mm = self.mm_per_px
        for d in decisions:
            self.stats["objects"] += 1
            if d.decision == "unejectable":
                pass                            # counted in stats["unejectable"] when decided
            elif d.decision == "reject":
                self.stats["rejected"] += 1
                key = d.reason.split(":")[0].split(" (")[0]
                self.reject_reasons[key] = self.reject_reasons.get(key, 0) + 1
                self.recent_rejects.append(d)
            else:
                self.stats["accepted"] += 1
            if self.audit is not None:
                cmd = d.command
                recs.append({
                    "type": "decision", "fragment_id": d.fragment_id,
                    "tick": int(round(d.centroid[0])), "tick0": d.tick0, "tick1": d.tick1,
                    "position": {"col": round(d.centroid[1], 2), "x_mm": round(d.centroid[1] * mm, 3),
                                 "col0": d.col0, "col1": d.col1},
                    "area_px": d.area_px, "parts": d.parts,
                    "score": None if d.score is None else round(d.score, 6),
                    "part_scores": None if d.part_scores is None else [round(s, 6) if math.isfinite(s) else None
                                                                       for s in d.part_scores],
                    "threshold": round(self.threshold_, 6),
                    "decision": d.decision, "reason": d.reason, "model_sha256": self.model_sha256,
                    "nozzles": None if cmd is None else [cmd.nozzle0, cmd.nozzle1],
                    "open_tick": None if cmd is None else cmd.open_tick,
                    "close_tick": None if cmd is None else cmd.close_tick,
                    "late": d.late, "latency_ms": round(d.latency_ms, 3), "flags": d.flags or [],
                })
        if recs:
            wa = time.perf_counter()
            self.audit.extend(recs)
            self.stage_seconds["audit"] += time.perf_counter() - wa
            self.decisions_logged += len(recs)
        if self._syncer is not None and self.blocks % self.config.audit_sync_blocks == 0:
            self._syncer.request()

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        return {"objects": self.stats["objects"], "stats": dict(self.stats), "reject_reasons": dict(self.reject_reasons),
                "threshold": self.threshold_, "model_sha256": self.model_sha256,
                "processing_seconds": self.processing_seconds, "blocks": self.blocks,
                "stage_seconds": dict(self.stage_seconds),
                "latency_ms_p50": self.latency.quantile(0.5), "latency_ms_p99": self.latency.quantile(0.99),
                "latency_ms_max": self.latency.max_seen, "decisions_logged": self.decisions_logged}
