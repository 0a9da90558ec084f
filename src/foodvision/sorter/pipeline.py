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
   a part larger in area than any single fragment (``cluster``), cut by a bad
   block or an encoder gap (``truncated``), when a feature cannot be computed
   or the classifier fails (``classifier_error``), or when its features lie far outside the training data
   (``out_of_distribution``: any standardised feature beyond ``ood_z``).  A
   bad block or a tick gap fires the whole bank over its ticks (``region``);
5. schedules ejection by encoder count (:class:`~foodvision.sorter.ejector.EjectorScheduler`);
6. appends one record per decision to a hash-chained audit log
   (:class:`foodvision.io.audit.AuditLog`), asking it for an fsync every
   ``audit_sync_blocks`` blocks.

The parts live in their own modules: :mod:`~foodvision.sorter.config`
(:class:`SorterConfig`), :mod:`~foodvision.sorter.decision` (:class:`Decision`),
:mod:`~foodvision.sorter.morphology` (hole filling, solidity, watershed split),
:mod:`~foodvision.sorter.scoring` (the compiled RBF decision) and
:mod:`~foodvision.sorter.latency` (:class:`LatencyHistogram`); they are
importable from here too.

State changes (start, warm-up, end of run) and fail-safe events (bad or
unplaced blocks, region rejects, classifier errors, late and unejectable
objects) are logged on the ``foodvision.sorter.pipeline`` logger
(:mod:`logging`; the CLI configures the handlers).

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
*Machine Vision Technology for Food Quality and Safety Inspections* (dissertation), section 5.5.4.
Beucher, S. and Meyer, F. (1993).  The morphological approach to segmentation:
the watershed transformation.  In: Mathematical Morphology in Image
Processing, 433-481 (the split of touching fragments).
"""

from __future__ import annotations

import gc
import logging
import math
import os
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from typing import Any

import cv2
import numpy as np

from foodvision.io.audit import AuditLog
from foodvision.sorter.config import SorterConfig
from foodvision.sorter.decision import Decision
from foodvision.sorter.ejector import (
    EjectorScheduler,
    FireCommand,
    NozzleBank,
    TickClock,
)
from foodvision.sorter.latency import LatencyHistogram
from foodvision.sorter.morphology import fill_holes, fill_holes_solidity, split_touching
from foodvision.sorter.scoring import CompiledRBF, compile_rbf
from foodvision.sorter.stream import BadRegion, LineBlock, Segment, StreamSegmenter
from foodvision.texture import extract_batch

__all__ = ["SorterConfig", "Decision", "WalnutSorter", "LatencyHistogram", "CompiledRBF", "fill_holes",
           "split_touching"]

_log = logging.getLogger(__name__)


class _EventRuns:
    """Log fail-safe events without flooding: the first of a run of one kind at its level, the rest at
    DEBUG, and at INFO the end of the run (the first block with none of that kind) with its count."""

    def __init__(self) -> None:
        self._open: dict[str, int] = {}
        self._seen: set[str] = set()
        self.quiet = False

    def event(self, kind: str, level: int, msg: str, *args: Any) -> None:
        self._seen.add(kind)
        if kind in self._open:
            self._open[kind] += 1
            _log.debug(msg, *args)
        else:
            self._open[kind] = 1
            _log.log(logging.DEBUG if self.quiet else level,
                     msg + " [%s; repeats at DEBUG until a block has none]", *args, kind)

    def end_block(self) -> None:
        for kind in [k for k in self._open if k not in self._seen]:
            _log.log(logging.DEBUG if self.quiet else logging.INFO, "%s: run of %d events ended", kind,
                     self._open.pop(kind))
        self._seen.clear()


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
                raise TypeError(f"model must be a foodvision WalnutModel (missing '{attr}'), "
                                f"got {type(model).__name__}")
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
            nj = int(self.config.n_jobs)
            self._n_workers = max(1, (os.cpu_count() or 1) + 1 + nj if nj < 0 else nj)
            self._pool = ThreadPoolExecutor(max_workers=self._n_workers, thread_name_prefix="sorter-features")
        self.model_sha256 = model.sha256
        self.feature_names = list(model.feature_names)
        if c.threshold is not None:
            self.threshold_ = float(c.threshold)
        else:
            self.threshold_ = float(model.threshold_for_shell_recall(c.target_shell_recall))
        self.min_area_px = int(math.ceil(c.min_area_mm2 / self.mm_per_px ** 2))
        self.max_single_area_px = int(c.max_single_area_mm2 / self.mm_per_px ** 2)
        #: the compiled decision function (None: the model's own method is used)
        self._svm: CompiledRBF | None = compile_rbf(model)
        self._next_id = 0
        self._busy_until = -math.inf      # virtual time at which the previous block was done
        self.processing_seconds = 0.0
        self.blocks = 0
        self.latency = LatencyHistogram()
        self.recent_rejects: deque[Decision] = deque(maxlen=12)
        self.stats: dict[str, int] = {"objects": 0, "accepted": 0, "rejected": 0, "late": 0, "unejectable": 0,
                                      "unejectable_regions": 0,
                                      "region_rejects": 0, "bad_regions": 0, "parts": 0, "split_objects": 0}
        self.reject_reasons: dict[str, int] = {}
        self.decisions_logged = 0
        #: the decisions of the last block processed (for after-the-fact accounting and live views)
        self.last_decisions: list[Decision] = []
        #: wall seconds per stage (segment, parts, classify, audit; the rest is scheduling and bookkeeping)
        self.stage_seconds = {"segment": 0.0, "parts": 0.0, "classify": 0.0, "audit": 0.0}
        self._quiet = False               # the warm-up's scratch sorter logs nothing above DEBUG
        self._events = _EventRuns()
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

        With an empty numba cache the model's texture kernels are compiled in
        a child process (:mod:`foodvision.texture._precompile`) while this
        process compiles the segmentation's, and are then loaded from the
        shared cache; with a warm cache no process is started.
        """
        t0 = time.perf_counter()
        from foodvision.texture._precompile import precompile_in_background

        # a cold numba cache: the texture kernels compile in a child process while this one compiles the
        # segmentation's (two cores); with a warm cache nothing is started
        child = precompile_in_background(self.feature_names)
        tmp = WalnutSorter(self.model, self.bank, nominal_ticks_per_s=self.clock.rate, mm_per_px=self.mm_per_px,
                           config=self.config, audit=None)
        tmp._quiet = tmp._events.quiet = True
        W = self.bank.width_px
        rng = np.random.default_rng(0)
        img = np.clip(self.reference_level + rng.normal(0, 2, (256, W)), 0, 255).astype(np.uint8)
        cv2.circle(img, (W // 2, 100), 40, int(0.4 * self.reference_level), -1)      # crosses a block boundary
        cv2.circle(img, (W // 2 + 79, 100), 40, int(0.5 * self.reference_level), -1)  # touching: the split path
        if child is not None:
            seg = StreamSegmenter(W, reference_level=self.reference_level, threshold=self.config.fg_threshold,
                                  min_area=self.config.speck_area_px,
                                  max_object_lines=self.segmenter.max_object_lines)
            for k in range(2):              # segmentation, stitching, crops, parts: no features yet
                for sg in seg.push(LineBlock(128 * k, img[128 * k:128 * (k + 1)], (128 * k + 127) / self.clock.rate,
                                             k))[0] + (seg.flush() if k else []):
                    tmp._parts(sg)
            try:
                child.wait(timeout=600)
            except Exception:  # noqa: BLE001 - the features then compile here
                child.kill()
                child.wait()
        for k in range(2):
            tmp.process(LineBlock(128 * k, img[128 * k:128 * (k + 1)], (128 * k + 127) / self.clock.rate, k))
        tmp.finish()
        for dt in (np.uint16, np.int32):      # both label widths the segmenter may use, and only the stats
            lab = np.zeros((2, W), dt)        # kernel it uses at this width (each one compiled is seconds)
            self.segmenter._label_stats(lab, 1)
        if freeze_gc:
            gc.collect()
            gc.freeze()
        dt = time.perf_counter() - t0
        _log.info("sorter warmed up in %.3f s (compiled decision: %s, gc frozen: %s)", dt, self._svm is not None,
                  freeze_gc)
        return dt

    # ------------------------------------------------------------------ classification
    def _classify(self, crops: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, list[str]]:
        """Scores of parts (NaN where failed) and a fail-safe reason per part ('' if fine)."""
        n = len(crops)
        scores = np.full(n, np.nan)
        reasons = [""] * n
        if n == 0:
            return scores, reasons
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
            self._events.event("classifier_error", logging.WARNING,
                               "feature extraction failed on %d parts (%s: %s): rejected as classifier_error", n,
                               type(exc).__name__, exc)
            return scores, [f"classifier_error: features: {exc}"] * n
        ok = np.isfinite(F).all(axis=1)
        for i in np.flatnonzero(~ok):
            reasons[i] = "classifier_error: feature not computable"
        if ok.any():
            try:
                s, zmax = self._decision(F[ok])
            except Exception as exc:  # noqa: BLE001 - any failure of the classifier fails safe
                self._events.event("classifier_error", logging.WARNING,
                                   "classifier failed on %d parts (%s: %s): rejected as classifier_error",
                                   int(ok.sum()), type(exc).__name__, exc)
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

    def _decision(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decision values and max |standardised feature| of feature rows."""
        if self._svm is not None:
            return self._svm.decision(F)
        z = self.model.scaler.transform(F)
        return np.asarray(self.model.decision_function_features(F), np.float64), np.abs(z).max(axis=1)

    def _parts(self, seg: Segment) -> tuple[list[np.ndarray], bool]:
        """Masks (in the crop frame) of the parts of an object to classify, and whether it is a
        cluster of touching fragments that could not be separated."""
        mask, sol = fill_holes_solidity(seg.mask)
        seg.mask = mask
        c = self.config
        if mask.sum() >= 2 * self.min_area_px and sol < c.solidity_split:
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
        if self.blocks == 0 and not self._quiet:
            _log.info("sorting started: model %s, %d features, threshold %.6g, %s", self.model_sha256[:12],
                      len(self.feature_names), self.threshold_,
                      "audited" if self.audit is not None else "NOT audited")
        if not isinstance(block, LineBlock) or not isinstance(block.tick0, (int, np.integer)):
            # no encoder count: the block cannot be placed on the belt; the next good block's
            # tick gap covers its lines (whole bank fired over them)
            self.stats["unplaced_blocks"] = self.stats.get("unplaced_blocks", 0) + 1
            self._events.event("unplaced_block", logging.WARNING,
                               "block without an encoder count (%s): not placed; the next block's tick gap is "
                               "fired over", type(block).__name__)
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
            self._events.event("timestamp_extrapolated", logging.INFO,
                               "block at tick %d has no valid timestamp: extrapolated from the encoder (%.6f s)",
                               int(block.tick0), t_est)
        rate = self.clock.update(block.tick1, float(block.t_end_s)) if t_ok else self.clock.rate
        try:
            segments, bad = self.segmenter.push(block)
        except Exception as exc:  # noqa: BLE001 - a block that breaks segmentation is a bad block
            n = max(int(np.shape(block.image)[0]) if np.ndim(block.image) else 1, 1)
            segments = self.segmenter.flush()
            self.segmenter.next_tick = int(block.tick0) + n
            bad = [BadRegion(int(block.tick0), int(block.tick0) + n - 1, f"bad_block: {type(exc).__name__}: {exc}")]
            self._events.event("segmentation_error", logging.WARNING,
                               "block at tick %d broke segmentation (%s: %s): its %d lines become a bad region",
                               int(block.tick0), type(exc).__name__, exc, n)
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
            self.audit.append({"type": "run_end", "stats": dict(self.stats),
                               "reject_reasons": dict(self.reject_reasons),
                               "decisions_logged": self.decisions_logged})
            self.audit.flush()
        self._events.end_block()            # end of stream: close every open run of events
        if not self._quiet:
            _log.info("sorting finished: %d objects, %d rejected (%s), %d late, %d unejectable, %d blocks",
                      self.stats["objects"], self.stats["rejected"], dict(self.reject_reasons), self.stats["late"],
                      self.stats["unejectable"], self.blocks)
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
                    self._events.event("unejectable", logging.WARNING,
                                       "object %d detected at tick %.0f, after its open tick %d: unejectable (%s)",
                                       fid, k_detect, cmd.open_tick, why)
                elif c.late_policy == "reject":
                    out_cmd = FireCommand(fid, cmd.nozzle0, cmd.nozzle1, cmd.open_tick, cmd.close_tick, k_detect,
                                          "late" if why == "meat" else why)
                    verdict, why = "reject", "late" if why == "meat" else why
                elif verdict == "reject":
                    verdict, why = "accept", f"late ({why})"
                if verdict != "unejectable":
                    self._events.event("late", logging.WARNING,
                                       "object %d decided at tick %.0f, after its open tick %d: %s (late, policy %r)",
                                       fid, k_decide, cmd.open_tick, verdict, c.late_policy)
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
                # a belt region is not an object: counted apart, so that rejected + accepted +
                # unejectable stays the number of objects
                self.stats["unejectable_regions"] += 1
            else:
                commands.append(cmd)
                self.stats["region_rejects"] += 1
            self._events.event("region_reject", logging.WARNING, "ticks %d-%d fired over by the whole bank (%s)%s",
                               br.tick0, br.tick1, br.reason, ": too late, unejectable" if cmd.late else "")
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
        self._events.end_block()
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
        if self.audit is not None and self.blocks % self.config.audit_sync_blocks == 0:
            self.audit.request_sync()

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        return {"objects": self.stats["objects"], "stats": dict(self.stats),
                "reject_reasons": dict(self.reject_reasons),
                "threshold": self.threshold_, "model_sha256": self.model_sha256,
                "processing_seconds": self.processing_seconds, "blocks": self.blocks,
                "stage_seconds": dict(self.stage_seconds),
                "latency_ms_p50": self.latency.quantile(0.5), "latency_ms_p99": self.latency.quantile(0.99),
                "latency_ms_max": self.latency.max_seen, "decisions_logged": self.decisions_logged}
