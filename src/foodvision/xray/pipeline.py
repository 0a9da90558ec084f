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
   The inspection of one product is the pure function
   :func:`foodvision.xray.product.inspect_product`; the inspector learns f_XL
   and the detector blur from the products and persists each result.

A product rejected without a full inspection (a bad line, no f_XL yet) also
raises a :class:`~foodvision.xray.detection.DetectionWarning`; the logger
``foodvision.xray.pipeline`` records the state changes (f_XL first fitted, blur
estimate fixed, gaps in the stream) at INFO and each product at DEBUG.

The pipeline never reads simulator truth; :mod:`foodvision.xray.evaluate`
scores its output against truth afterwards.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections import deque
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from foodvision._progress import Progress, report
from foodvision.io.atomic import atomic_write_npz
from foodvision.xray.block import TickBlock, as_tick_block
from foodvision.xray.compensation import XLAccumulator, XLMapping, attenuation, compensate
from foodvision.xray.config import InspectorConfig
from foodvision.xray.detection import DetectionWarning
from foodvision.xray.product import ProductImage, ProductInspection, ProductResult, inspect_product, product_image
from foodvision.xray.range import MEASURED, UNKNOWN, RangeMapper, SheetRegistration
from foodvision.xray.source import blocks_from_ticks
from foodvision.xray.stripe import detect_stripe, detect_stripe_windows

logger = logging.getLogger(__name__)

__all__ = ["InspectorConfig", "Inspector", "ProductResult"]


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
    workers : int, default 0
        Threads that inspect finished products (:func:`~foodvision.xray.product.inspect_product`)
        and write their crops while the calling thread maps the range and segments the next ticks
        (the numerical kernels release the interpreter lock, so two cores share the work).  0: all
        in the calling thread, and :meth:`feed` returns each product in the block where it
        finished.  With workers, a product's result comes out of a later :meth:`feed` (or
        :meth:`finish`) once its inspection is done, still in stream order, with identical
        decisions; at most ``2 * workers + 1`` products are in flight (constant memory).  The audit
        log is appended, and warnings are raised, in the calling thread, in stream order.  With
        workers, :meth:`run` also reads a recording (a source with ``blocks``) 2 blocks ahead in
        another thread.

    Examples
    --------
    ``for r in Inspector(...).run(source): ...`` -- see :meth:`run`.
    """

    def __init__(self, mapper: RangeMapper, dark, bright, *, pitch_mm: float = 0.4, pixel_mm: float = 0.368,
                 config: InspectorConfig | None = None, audit=None, crops_dir=None, workers: int = 0) -> None:
        if not isinstance(mapper, RangeMapper):
            raise TypeError(f"mapper must be a RangeMapper, got {type(mapper).__name__}")
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 0:
            raise ValueError(f"workers must be an int >= 0 (threads inspecting finished products; 0: none), "
                             f"got {workers!r}")
        self.workers = int(workers)
        self._pool: ThreadPoolExecutor | None = None
        self._pending: deque = deque()
        #: CPU seconds spent in feed()/finish() by the calling thread, by the worker threads inspecting
        #: products, and by the thread reading a recording ahead (``time.thread_time``): on an otherwise
        #: idle 2-core machine the loop's wall time is about max(calling thread, total / 2).
        self.cpu_seconds = {"calling_thread": 0.0, "workers": 0.0, "reader": 0.0}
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

    def _rows(self, block: TickBlock) -> dict:
        cfg = self.config
        if block.profiles:
            return {n: np.asarray(p[0], np.float64) for n, p in block.profiles.items() if p is not None}
        if block.windows:
            out = {}
            for n, w in block.windows.items():
                if w is None:
                    continue
                rows, _ = detect_stripe_windows(w[0], w[1], method=cfg.stripe_method, min_peak=cfg.stripe_min_peak,
                                                background=cfg.stripe_background)
                out[n] = rows
            return out
        if block.frames:
            out = {}
            nt = block.n_ticks
            for n, frames in block.frames.items():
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

    def _xray(self, block: TickBlock, nt: int) -> tuple[np.ndarray, np.ndarray]:
        xr = block.xray
        bad = np.zeros(nt, bool)
        if xr is None:
            return np.full((nt, self.n_pixels), np.nan), ~bad
        xr = np.asarray(xr)
        if xr.shape != (nt, self.n_pixels):
            logger.debug("ticks %d-%d: X-ray lines of shape %s, expected %s: flagged bad", block.k0, block.k1 - 1,
                         xr.shape, (nt, self.n_pixels))
            return np.full((nt, self.n_pixels), np.nan), ~bad
        A = attenuation(xr, self.dark, self.bright)
        T = np.exp(-A)
        implausible = (T > 1.3) | (T <= 1.5e-4) | ~np.isfinite(A)
        bad = implausible.mean(axis=1) > 0.2
        A[bad] = np.nan
        return A, bad

    def feed(self, block: TickBlock | Mapping[str, Any]) -> list[ProductResult]:
        """Process one block; return the products that finished in it.

        Parameters
        ----------
        block : TickBlock or dict
            The ticks ``[k0, k1)`` (:class:`~foodvision.xray.block.TickBlock`; a dict of the same keys
            is converted).

        Returns
        -------
        list of ProductResult
            In stream order; usually empty (a product finishes a few ticks after it has passed).

        Notes
        -----
        With a misaligned laser sheet (``mapper.tick_offsets``) the range
        samples are registered with the X-ray lines that see the same belt
        points (:class:`~foodvision.xray.range.SheetRegistration`): the X-ray
        lines then wait ``lead`` ticks for the CCD frames they need, so a
        block's last ``lead`` ticks are processed with the next block (or by
        :meth:`finish`).
        """
        t0 = time.perf_counter()
        c0 = time.thread_time()
        block = as_tick_block(block)
        k0, k1 = block.k0, block.k1
        nt = k1 - k0
        if nt <= 0:
            return []
        A, bad = self._xray(block, nt)
        done: list[ProductResult] = []
        if self._reg is None:
            try:
                rows = self._rows(block)
                D, flag = self.mapper.range_lines(rows) if rows else (None, None)
            except (ValueError, KeyError) as exc:
                logger.debug("ticks %d-%d: no range (%s): the lines are flagged bad", k0, k1 - 1, exc)
                D, flag = None, None
            done += self._segment(k0, A, bad, D, flag)
        else:
            if self._reg.expected_k0 is not None and self._reg.expected_k0 != k0:
                logger.info("gap in the stream before tick %d (expected %d): pending ticks finished first", k0,
                            self._reg.expected_k0)
                done += self._flush_registration()  # a gap in the stream: finish the pending ticks first
            try:
                rows = self._rows(block)
            except (ValueError, KeyError) as exc:
                logger.debug("ticks %d-%d: no stripe rows (%s)", k0, k1 - 1, exc)
                rows = {}
            self._xq_A.append(A)
            self._xq_bad.append(bad)
            j0, D, flag = self._reg.push(k0, k1, rows)
            done += self._segment(j0, *self._take_xray(D.shape[0]), D, flag)
        self.ticks_seen += nt
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds["calling_thread"] += time.thread_time() - c0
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
                    done += self._product_passed()
            elif self._buf:
                self._buf.append(row)
                self._gap += 1
                if self._gap >= cfg.end_gap_ticks:
                    done += self._product_passed()
            else:
                self._pre.append(row)
        return done

    def finish(self) -> list[ProductResult]:
        """Inspect the ticks still pending (registration delay) and a product still in the buffer."""
        t0 = time.perf_counter()
        c0 = time.thread_time()
        done = self._flush_registration()
        if self._buf:
            done += self._product_passed()
        done += self._drain(wait=True)
        self.close()
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds["calling_thread"] += time.thread_time() - c0
        return done

    def close(self) -> None:
        """Stop the worker threads (after the products in flight); :meth:`finish` calls it.  A later
        :meth:`feed` starts them again."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)

    def run(self, source, progress: Progress | None = None, block: int = 256):
        """Inspect a whole source; yield each product's result as it leaves the beam.

        Parameters
        ----------
        source
            Has ``blocks(block)`` (:class:`~foodvision.xray.source.ProfileSegment`,
            :class:`~foodvision.xray.source.IterSource`) or is an iterable of ``TickData`` (the live
            twin, a frames recording).
        progress : callable(done, total), optional
            Called after each block with the ticks inspected so far and the ticks of the source
            (``len(source)``; None when the source has no length), the protocol of
            :mod:`foodvision._progress`.
        block : int
            Ticks per block, for sources that cut their own blocks.

        Yields
        ------
        ProductResult
        """
        it = source.blocks(block) if hasattr(source, "blocks") else blocks_from_ticks(source, self.n_pixels)
        if self.workers > 0 and hasattr(source, "blocks"):
            # a source that cuts its own blocks (a recording, an IterSource): the next blocks are read and
            # decoded in a thread too (a source of single ticks is iterated here, where it may belong)
            it = _prefetched(it, 2, self.cpu_seconds)
        try:
            total = len(source)
        except TypeError:
            total = None
        try:
            for b in it:
                yield from self.feed(b)
                report(progress, self.ticks_seen, total)
            yield from self.finish()
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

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

    def _take_product(self) -> list:
        """The buffered lines of the product that has passed (with the context before it); keeps the last
        ``margin_ticks`` lines as context of the next."""
        cfg = self.config
        rows = list(self._pre) + self._buf
        self._pre.clear()
        tail = self._buf[-cfg.margin_ticks:] if cfg.margin_ticks else []
        self._buf = []
        self._gap = 0
        for r in tail:
            self._pre.append(r)
        return rows

    def _learn(self, image: ProductImage) -> None:
        """f_XL from the data itself (measured pixels only; robust to contaminants), and the detector blur
        from the first products when the configuration does not fix it."""
        cfg = self.config
        A, D, good = image.attenuation, image.range_mm, image.good
        self.acc.add(D, A, good & (image.flags == MEASURED))
        first = self.mapping is None
        try:
            self.mapping = self.acc.fit(cfg.degree)
            self.mapping_history.append([float(c) for c in self.mapping.coef_])
        except ValueError as exc:
            logger.debug("product %d: f_XL not refitted (%s)", image.index, exc)
        else:
            if first:
                logger.info("f_XL first fitted on product %d: coefficients %s", image.index,
                            [round(float(c), 5) for c in self.mapping.coef_])
        if self.mapping is not None and cfg.psf_sigma_px is None and self._psf_seen < self._PSF_PRODUCTS:
            self.psf_sigma_px = self._estimate_psf(A, D, good & (D > cfg.d_min_mm))
            if self._psf_seen == self._PSF_PRODUCTS:
                logger.info("detector blur estimated from %d products: sigma %.2f px (now fixed)",
                            self._PSF_PRODUCTS, self.psf_sigma_px)

    def _write_crop(self, inspection: ProductInspection) -> None:
        """Write the product's crop file as ``save_crops`` says and set ``result.crop`` (any thread)."""
        cfg = self.config
        res = inspection.result
        want_crop = self.crops_dir is not None and (cfg.save_crops == "all"
                                                    or (cfg.save_crops == "rejects" and res.decision == "reject"))
        if want_crop:
            self.crops_dir.mkdir(parents=True, exist_ok=True)
            name = f"product_{res.index:05d}.npz"
            atomic_write_npz(self.crops_dir / name, inspection.crop_arrays(), overwrite=True,
                             compresslevel=cfg.crop_compresslevel)
            res.crop = name

    def _record(self, inspection: ProductInspection) -> ProductResult:
        """Append a reject to the audit log, warn about a product that could not be fully inspected;
        return its result (calling thread, stream order)."""
        res = inspection.result
        im = inspection.image
        if res.reasons and any(r == "no f_XL yet" or r.startswith("incomplete") for r in res.reasons):
            why = "; ".join(r for r in res.reasons if not r.endswith("detection(s)"))
            warnings.warn(f"product {res.index} (ticks {res.ticks[0]}-{res.ticks[1]}) rejected without a full "
                          f"inspection: {why}", DetectionWarning, stacklevel=3)
        if self.audit is not None and res.decision == "reject":
            self.audit.append({"event": "reject", "product": res.index, "tick": res.ticks,
                               "position_mm": {"along": [res.ticks[0] * self.pitch_mm, res.ticks[1] * self.pitch_mm],
                                               "across": [im.u0 * self.pixel_mm, (im.u1 - 1) * self.pixel_mm]},
                               "reasons": res.reasons, "detections": [d.to_dict() for d in res.detections],
                               "crop": res.crop})
        logger.debug("product %d (ticks %d-%d): %s, %d detection(s)", res.index, res.ticks[0], res.ticks[1],
                     res.decision, len(res.detections))
        return res

    def _persist(self, inspection: ProductInspection) -> ProductResult:
        """Write the product's crop (as ``save_crops`` says), append a reject to the audit log, warn about a
        product that could not be fully inspected; return its result (``crop`` set)."""
        self._write_crop(inspection)
        return self._record(inspection)

    def _inspect(self, image: ProductImage, mapping, psf_sigma_px) -> tuple[ProductInspection, float]:
        """Inspect one product and write its crop: the part a worker thread runs (no shared state).
        Returns the inspection and the thread's CPU seconds."""
        c0 = time.thread_time()
        inspection = inspect_product(image, mapping, psf_sigma_px, self.config, pitch_mm=self.pitch_mm,
                                     pixel_mm=self.pixel_mm, return_field=self.crops_dir is not None)
        self._write_crop(inspection)
        return inspection, time.thread_time() - c0

    def _done(self, fut) -> ProductResult:
        inspection, cpu = fut.result()
        self.cpu_seconds["workers"] += cpu
        return self._record(inspection)

    def _drain(self, wait: bool) -> list[ProductResult]:
        """Results of the products in flight that are done, in stream order (all of them if ``wait``)."""
        out = []
        while self._pending and (wait or self._pending[0].done()):
            out.append(self._done(self._pending.popleft()))
        return out

    def _finish_product(self) -> ProductResult:
        """The product in the buffer has passed: crop it, learn from it, inspect it, persist the result."""
        image = product_image(self._take_product(), self._n_products, self.n_pixels, self.config)
        self._n_products += 1
        self._learn(image)
        return self._record(self._inspect(image, self.mapping, self.psf_sigma_px)[0])

    def _product_passed(self) -> list[ProductResult]:
        """The product in the buffer has passed: the results ready now.

        Without workers, :meth:`_finish_product` (this product's result); with workers, the product is
        cropped and learnt from here, inspected by a worker thread, and the results of the products in
        flight that are done are returned (at most ``2 * workers + 1`` stay in flight).
        """
        if self.workers == 0:
            return [self._finish_product()]
        image = product_image(self._take_product(), self._n_products, self.n_pixels, self.config)
        self._n_products += 1
        self._learn(image)
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="foodvision-inspect")
        # self.mapping is replaced (never changed in place) by the next _learn: the worker keeps this one
        self._pending.append(self._pool.submit(self._inspect, image, self.mapping, self.psf_sigma_px))
        out = self._drain(wait=False)
        while len(self._pending) > 2 * self.workers + 1:
            out.append(self._done(self._pending.popleft()))
        return out


def _prefetched(blocks, depth: int, cpu: dict):
    """Iterate ``blocks`` in a background thread, at most ``depth`` blocks ahead (same blocks, same order;
    an exception of the source is raised here, where the block would have come).  The thread's CPU
    seconds are added to ``cpu["reader"]``."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=max(1, int(depth)))
    stop = threading.Event()
    end = object()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def reader() -> None:
        c0 = time.thread_time()
        try:
            for b in blocks:
                if not put((b, None)):
                    return
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            put((None, exc))
            return
        finally:
            cpu["reader"] = cpu.get("reader", 0.0) + time.thread_time() - c0
        put((end, None))

    t = threading.Thread(target=reader, name="foodvision-read", daemon=True)
    t.start()
    try:
        while True:
            item, exc = q.get()
            if exc is not None:
                raise exc
            if item is end:
                return
            yield item
    finally:
        stop.set()
        t.join(timeout=5.0)
