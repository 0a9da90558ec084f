"""Streaming segmentation of a backlit line-scan image, in constant memory.

The camera delivers *line blocks*: ``n`` consecutive lines of ``width`` pixels,
each line tagged with its encoder tick.  :class:`StreamSegmenter` turns the
stream into complete objects (fragments, or touching fragments as one object):

1. **Flat field.**  A per-column estimate of the bright backlight is kept from
   the background pixels of every block (exponential average), so that slow
   illumination drift and the across-width non-uniformity of the light are
   divided out; object crops are rescaled to ``reference_level`` (the
   background grey of the images the model was trained on).
2. **Foreground.**  A pixel is foreground when its raw value is below
   ``threshold`` times the backlight of its column, i.e. its flat-fielded value
   below ``threshold * reference_level`` (walnut fragments absorb: even
   translucent light meat is darker than the bare diffusing belt).  One
   compiled pass gives the foreground and the background statistics.
3. **Stitching.**  Connected components (8-connectivity, OpenCV) are labelled
   on each block alone, so every pixel is labelled once.  An object that
   reaches the block's last line is kept *open* (its pieces, flat-fielded
   crops with their masks, and running area, extent and centroid sums) with
   the id of each of its pixels on that line; a component of the next block
   that touches one of those pixels (8-connected: the pixel above or either
   diagonal) joins the object, and objects can merge through it (union-find).
   An object is emitted exactly once, when none of its pixels reaches the last
   line, its pieces assembled into one crop.  An open object never spans more
   than ``max_object_lines``: a longer one (a jam) is emitted as ``oversize``
   and the sorter rejects it.
4. **Bad data.**  A block of the wrong shape or dtype, or with too little
   background to be a plausible backlit image (lamp failure, sensor glitch), or
   a gap in the encoder ticks (dropped lines) is not segmented: its tick range
   is returned as a *bad region* (the sorter fires the whole bank over it) and
   the open objects that run into it are emitted flagged ``truncated``.

Memory is bounded by one block plus the crops of the open objects (at most
``max_object_lines`` long each), whatever the length of the stream.

References
----------
Wu, K., Otoo, E. and Suzuki, K. (2009).  Optimizing two-pass connected-component
labeling algorithms.  Pattern Analysis and Applications 12(2), 117-135.
doi:10.1007/s10044-008-0109-y (the labelling behind ``cv2.connectedComponents``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from foodvision._validation import check_positive
from foodvision.sorter import _kernels

__all__ = ["LineBlock", "Segment", "BadRegion", "StreamSegmenter"]


@dataclass
class LineBlock:
    """A block of consecutive camera lines.

    Attributes
    ----------
    tick0 : int
        Encoder tick of the first line; line ``i`` has tick ``tick0 + i``.
    image : ndarray, shape (n_lines, width), uint8
        Backlit grey levels, row = line (time), column = position across the belt.
    t_end_s : float
        Acquisition timestamp of the last line, seconds (camera clock).
    index : int
        Block counter of the source.
    """

    tick0: int
    image: np.ndarray
    t_end_s: float
    index: int = 0

    @property
    def n_lines(self) -> int:
        return int(np.shape(self.image)[0]) if np.ndim(self.image) >= 1 else 0

    @property
    def tick1(self) -> int:
        """Tick of the last line."""
        return self.tick0 + self.n_lines - 1


@dataclass
class Segment:
    """One complete object found in the stream.

    Attributes
    ----------
    tick0, tick1 : int
        First and last encoder tick (line) of the object.
    col0, col1 : int
        First and last column.
    image : ndarray, shape (h, w), uint8
        Flat-fielded grey crop: the bounding box plus ``crop_margin`` pixels on
        each side where the stream has them (texture features need a pixel's
        whole 3 x 3 neighbourhood inside the image).  Only the object's pixels
        (``mask``) are defined; of an object stitched across blocks, crop
        pixels outside every piece hold ``reference_level``.
    mask : ndarray of bool, same shape
        The object's pixels in the crop.
    crop_tick0, crop_col0 : int
        Tick and column of the crop's first row and column.
    area : int
        Pixels.
    centroid : (float, float)
        (tick, col) of the centre of mass.
    flags : list of str
        ``"oversize"`` (longer than ``max_object_lines``), ``"truncated"`` (ran
        into a bad block or a tick gap), ``"edge"`` (touches the belt edge).
    """

    tick0: int
    tick1: int
    col0: int
    col1: int
    image: np.ndarray
    mask: np.ndarray
    area: int
    centroid: tuple[float, float]
    flags: list[str] = field(default_factory=list)
    last_block: int = 0
    crop_tick0: int = 0
    crop_col0: int = 0


@dataclass
class BadRegion:
    """Ticks ``tick0..tick1`` (inclusive) that could not be inspected, and why."""

    tick0: int
    tick1: int
    reason: str


class _Open:
    """An object that may continue in the next block: its pieces and running statistics (global)."""

    __slots__ = ("pieces", "area", "top", "bottom", "left", "right", "sum_r", "sum_c")

    def __init__(self) -> None:
        self.pieces: list[tuple] = []
        self.area = 0
        self.top = self.left = 1 << 62
        self.bottom = self.right = -1
        self.sum_r = self.sum_c = 0.0

    @classmethod
    def merge(cls, objs: list[_Open]) -> _Open:
        out = cls()
        for o in objs:
            out.pieces += o.pieces
            out.area += o.area
            out.top, out.bottom = min(out.top, o.top), max(out.bottom, o.bottom)
            out.left, out.right = min(out.left, o.left), max(out.right, o.right)
            out.sum_r += o.sum_r
            out.sum_c += o.sum_c
        return out

    def add(self, st: list, tick0: int, piece: tuple) -> None:
        """Add a component with stats row ``st`` (block-local) of the block starting at ``tick0``."""
        a = int(st[0])
        self.pieces.append(piece)
        self.area += a
        self.top, self.bottom = min(self.top, tick0 + int(st[1])), max(self.bottom, tick0 + int(st[2]))
        self.left, self.right = min(self.left, int(st[3])), max(self.right, int(st[4]))
        self.sum_r += float(st[5]) + a * tick0
        self.sum_c += float(st[6])


class StreamSegmenter:
    """Segment a stream of :class:`LineBlock` into complete objects.

    Parameters
    ----------
    width : int
        Pixels per line.
    reference_level : float
        Grey level of the bare backlight after flat-fielding (the background of
        the model's training images), 1..255.
    threshold : float
        Foreground when flat-fielded grey < ``threshold * reference_level``
        (0 < threshold < 1).
    min_area : int
        Components smaller than this (pixels) are sensor noise and ignored.
    max_object_lines : int
        Longest object (lines) carried across blocks; longer ones are emitted
        flagged ``oversize``.
    min_background_fraction : float
        A block with a smaller fraction of background pixels is bad.
    background_smoothing : float
        Weight of a new block in the per-column backlight average (0..1].
    min_backlight : float
        Raw grey level (column-wise 90th percentile, median over the width)
        below which a block is bad (lamp failure).
    max_saturated_fraction : float
        A block with more saturated (255) pixels than this is bad: an
        over-exposed line can hide a fragment.
    crop_margin : int
        Background pixels kept around each object's bounding box in its crop.

    Notes
    -----
    The backlight estimate starts from the first good block (column-wise 90th
    percentile, which is background on any plausible belt) and is then updated
    only from background pixels, so fragments never darken it.
    """

    def __init__(self, width: int, *, reference_level: float = 235.0, threshold: float = 0.82,
                 min_area: int = 12, max_object_lines: int = 400, min_background_fraction: float = 0.3,
                 background_smoothing: float = 0.2, min_backlight: float = 40.0,
                 max_saturated_fraction: float = 0.05, crop_margin: int = 2) -> None:
        if not isinstance(width, (int, np.integer)) or width <= 0:
            raise ValueError(f"width must be a positive integer (pixels per line), got {width!r}")
        self.width = int(width)
        self.reference_level = check_positive(reference_level, "reference_level")
        if not 0 < threshold < 1:
            raise ValueError(f"threshold must be in (0, 1) (fraction of the backlight), got {threshold!r}")
        self.threshold = float(threshold)
        if int(min_area) < 1:
            raise ValueError(f"min_area must be >= 1 pixel, got {min_area!r}")
        self.min_area = int(min_area)
        if int(max_object_lines) < 2:
            raise ValueError(f"max_object_lines must be >= 2, got {max_object_lines!r}")
        self.max_object_lines = int(max_object_lines)
        if not 0 <= min_background_fraction < 1:
            raise ValueError(f"min_background_fraction must be in [0, 1), got {min_background_fraction!r}")
        self.min_background_fraction = float(min_background_fraction)
        if not 0 < background_smoothing <= 1:
            raise ValueError(f"background_smoothing must be in (0, 1], got {background_smoothing!r}")
        self.background_smoothing = float(background_smoothing)
        self.min_backlight = check_positive(min_backlight, "min_backlight")
        if not 0 <= max_saturated_fraction <= 1:
            raise ValueError(f"max_saturated_fraction must be in [0, 1], got {max_saturated_fraction!r}")
        self.max_saturated_fraction = float(max_saturated_fraction)
        if int(crop_margin) < 0:
            raise ValueError(f"crop_margin must be >= 0 pixels, got {crop_margin!r}")
        self.crop_margin = int(crop_margin)
        self.backlight: np.ndarray | None = None  # per-column backlight, float32
        self.next_tick: int | None = None
        self._open: dict[int, _Open] = {}        # objects that reached the last line of the previous block
        self._last_ids: np.ndarray | None = None   # open-object id of each pixel of that line (-1 none)
        self._next_open = 0
        self._pairs = np.empty((3 * self.width, 2), np.int64)
        self.blocks_seen = 0
        self.bad_blocks = 0

    # ------------------------------------------------------------------ helpers
    def _check_block(self, block: LineBlock) -> str | None:
        img = block.image
        if not isinstance(img, np.ndarray) or img.ndim != 2:
            return f"image is not a 2-D array (got {type(img).__name__} of shape {np.shape(img)})"
        if img.dtype != np.uint8:
            return f"image dtype is {img.dtype}, expected uint8"
        if img.shape[1] != self.width:
            return f"image has {img.shape[1]} columns, expected {self.width}"
        if img.shape[0] == 0:
            return "block has no lines"
        if not np.isfinite(block.t_end_s):
            return "block timestamp is not finite"
        return None

    def _init_backlight(self, img: np.ndarray) -> str | None:
        level = np.percentile(img[:: max(1, img.shape[0] // 32)], 90, axis=0).astype(np.float32)
        med = float(np.median(level))
        if med < self.min_backlight:
            return f"backlight level {med:.0f} is below min_backlight={self.min_backlight:.0f}: lamp failure"
        self.backlight = np.maximum(level, 1.0)
        return None

    def _foreground(self, img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
        """Foreground (uint8 0/1) in the raw domain: raw < threshold * backlight of the column."""
        thr = np.ceil(self.threshold * self.backlight).astype(np.int32)
        fg = np.empty(img.shape, np.uint8)
        bg_sum = np.empty(self.width, np.float64)
        bg_cnt = np.empty(self.width, np.int64)
        n_fg, n_sat = _kernels.threshold_block(img, thr, fg, bg_sum, bg_cnt)
        return fg, bg_sum, bg_cnt, int(n_fg), int(n_sat)

    def _update_backlight(self, bg_sum: np.ndarray, bg_cnt: np.ndarray, n_lines: int) -> None:
        ok = bg_cnt >= max(4, n_lines // 8)
        if ok.any():
            mean = (bg_sum[ok] / bg_cnt[ok]).astype(np.float32)
            self.backlight[ok] += self.background_smoothing * (mean - self.backlight[ok])

    def flat_field(self, raw: np.ndarray, col0: int) -> np.ndarray:
        """Flat-field a raw crop whose first column is ``col0`` to ``reference_level``."""
        gain = (self.reference_level / self.backlight[col0:col0 + raw.shape[1]]).astype(np.float32)
        out = np.empty(raw.shape, np.uint8)
        _kernels.flat_field_crop(np.ascontiguousarray(raw), gain, out)
        return out

    def _piece(self, labels: np.ndarray, img: np.ndarray, st: list, k: int, tick0: int) -> tuple:
        """(crop tick, crop col, flat-fielded crop, mask) of component ``k`` (stats row ``st``) of a
        block, with the margin."""
        p = self.crop_margin
        top, bottom, left, right = int(st[1]), int(st[2]), int(st[3]), int(st[4])
        ya, yb = max(top - p, 0), min(bottom + 1 + p, labels.shape[0])
        xa, xb = max(left - p, 0), min(right + 1 + p, labels.shape[1])
        mask = labels[ya:yb, xa:xb] == k
        return tick0 + ya, xa, self.flat_field(img[ya:yb, xa:xb], xa), mask

    def _segment(self, obj: _Open, flags: list[str]) -> Segment:
        """Assemble an object's pieces into one crop."""
        fl = list(flags)
        if obj.left == 0 or obj.right == self.width - 1:
            fl.append("edge")
        if len(obj.pieces) == 1:
            r0, c0, im, m = obj.pieces[0]
        else:
            r0 = min(q[0] for q in obj.pieces)
            c0 = min(q[1] for q in obj.pieces)
            r1 = max(q[0] + q[3].shape[0] for q in obj.pieces)
            c1 = max(q[1] + q[3].shape[1] for q in obj.pieces)
            im = np.full((r1 - r0, c1 - c0), min(255, int(round(self.reference_level))), np.uint8)
            m = np.zeros((r1 - r0, c1 - c0), np.bool_)
            for pr, pc, pim, pm in obj.pieces:
                h, w = pm.shape
                im[pr - r0:pr - r0 + h, pc - c0:pc - c0 + w] = pim
                m[pr - r0:pr - r0 + h, pc - c0:pc - c0 + w] |= pm
        a = max(obj.area, 1)
        return Segment(obj.top, obj.bottom, obj.left, obj.right, im, m, obj.area,
                       (obj.sum_r / a, obj.sum_c / a), fl, self.blocks_seen, r0, c0)

    @staticmethod
    def _label(mask: np.ndarray, n_fg: int | None = None) -> tuple[int, np.ndarray, np.ndarray]:
        """8-connected labelling and per-label (area, top, bottom, left, right, sum_rows, sum_cols).

        ``cv2.connectedComponents`` without its stats plus one compiled pass
        for them is about 3 times faster than ``connectedComponentsWithStats``;
        16-bit labels (when fewer than 65535 foreground pixels guarantee they
        fit) are faster again, and so is the pass by runs
        (:func:`~foodvision.sorter._kernels.component_stats_runs`, when a line
        is a whole number of 8-byte words: any width divisible by 4).
        """
        small = n_fg is not None and n_fg < 65535
        n, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_16U if small else cv2.CV_32S)
        return n, labels, StreamSegmenter._label_stats(labels, n)

    @staticmethod
    def _label_stats(labels: np.ndarray, n: int) -> np.ndarray:
        if labels.strides[0] % 8 == 0 and labels.strides[1] == labels.itemsize:
            # background skipped 8 bytes at a time, runs added at once (2x faster, same stats)
            return _kernels.component_stats_runs(labels, labels.view(np.uint64), n)
        return _kernels.component_stats(labels, n)

    def _drain_open(self, flag: str) -> list[Segment]:
        """Emit the open objects (they can no longer continue) flagged ``flag``."""
        out = [self._segment(o, [flag]) for o in self._open.values() if o.area >= self.min_area]
        self._open = {}
        self._last_ids = None
        return out

    # ------------------------------------------------------------------ public
    def push(self, block: LineBlock) -> tuple[list[Segment], list[BadRegion]]:
        """Segment one block.

        Parameters
        ----------
        block : LineBlock

        Returns
        -------
        segments : list of Segment
            Objects completed by this block (in order of their first tick).
        bad : list of BadRegion
            Tick ranges that could not be inspected (a tick gap before this
            block, or this block itself if it is bad).
        """
        self.blocks_seen += 1
        out: list[Segment] = []
        bad: list[BadRegion] = []
        n_lines = block.n_lines
        if self.next_tick is not None and block.tick0 != self.next_tick:
            if block.tick0 > self.next_tick:
                bad.append(BadRegion(self.next_tick, block.tick0 - 1, "tick_gap"))
            else:
                bad.append(BadRegion(block.tick0, self.next_tick - 1, "tick_overlap"))
            out += self._drain_open("truncated")
        problem = self._check_block(block)
        if problem is None and self.backlight is None:
            problem = self._init_backlight(block.image)
        if problem is None:
            img = np.ascontiguousarray(block.image)
            fg, bg_sum, bg_cnt, n_fg, n_sat = self._foreground(img)
            bg_frac = 1.0 - n_fg / img.size
            if bg_frac < self.min_background_fraction:
                problem = (f"only {bg_frac:.0%} of the block is background (expected >= "
                           f"{self.min_background_fraction:.0%}): lamp or sensor failure")
            elif n_sat > self.max_saturated_fraction * img.size:
                problem = (f"{n_sat / img.size:.0%} of the pixels are saturated (> "
                           f"{self.max_saturated_fraction:.0%}): over-exposed, fragments may be invisible")
        if problem is not None:
            self.bad_blocks += 1
            n_bad = max(n_lines, 1)
            bad.append(BadRegion(block.tick0, block.tick0 + n_bad - 1, f"bad_block: {problem}"))
            out += self._drain_open("truncated")
            self.next_tick = block.tick0 + n_bad
            return out, bad
        self._update_backlight(bg_sum, bg_cnt, n_lines)
        self.next_tick = block.tick0 + n_lines
        out += self._stitch(img, fg, n_fg, block.tick0)
        out.sort(key=lambda q: q.tick0)
        return out, bad

    def _stitch(self, img: np.ndarray, fg: np.ndarray, n_fg: int, tick0: int) -> list[Segment]:
        """Label the block alone and join its components to the open objects across the boundary.

        Every pixel is labelled once: a component of the new block that touches
        (8-connected) the previous block's last line through an open object's
        pixel joins that object (objects can merge through it); an object none
        of whose pixels reach the block's last line is complete.
        """
        rows = fg.shape[0]
        n, labels, st = self._label(fg, n_fg)
        # union-find over the new components (1..n-1) and the open objects (n + index)
        open_ids = list(self._open)
        parent = list(range(n + len(open_ids)))

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        if open_ids and self._last_ids is not None:
            index = {oid: n + j for j, oid in enumerate(open_ids)}
            # int32 whatever the label width: one compiled specialisation
            m = _kernels.boundary_pairs(labels[0].astype(np.int32), self._last_ids, self._pairs)
            for lab, oid in set(map(tuple, self._pairs[:m].tolist())):
                ra, rb = find(int(lab)), find(index[int(oid)])
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
        stl = st.tolist()
        groups: dict[int, tuple[list[int], list[int]]] = {}
        for k in range(1, n):
            a, top, bottom = stl[k][0], stl[k][1], stl[k][2]
            if a < self.min_area and top > 0 and bottom < rows - 1:
                continue                               # a speck that can join nothing
            groups.setdefault(find(k), ([], []))[0].append(k)
        for j, oid in enumerate(open_ids):
            groups.setdefault(find(n + j), ([], []))[1].append(oid)
        out: list[Segment] = []
        new_open: dict[int, _Open] = {}
        lab2open = np.full(n, -1, np.int64)
        for comps, olds in groups.values():
            if not comps:                              # an open object that did not continue
                o = self._open[olds[0]]
                if o.area >= self.min_area:
                    out.append(self._segment(o, []))
                continue
            obj = _Open.merge([self._open[oid] for oid in olds])
            for k in comps:
                obj.add(stl[k], tick0, self._piece(labels, img, stl[k], k, tick0))
            if any(stl[k][2] == rows - 1 for k in comps):
                if obj.bottom - obj.top + 1 >= self.max_object_lines:
                    out.append(self._segment(obj, ["oversize"]))
                    continue
                oid = self._next_open
                self._next_open += 1
                new_open[oid] = obj
                lab2open[comps] = oid
            elif obj.area >= self.min_area:
                out.append(self._segment(obj, []))
        self._open = new_open
        self._last_ids = lab2open[labels[-1]] if new_open else None
        return out

    def flush(self) -> list[Segment]:
        """End of stream: emit the objects still open (flagged ``truncated``)."""
        return self._drain_open("truncated")

    @property
    def carry_lines(self) -> int:
        """Lines spanned by the longest object still open."""
        return max((o.bottom - o.top + 1 for o in self._open.values()), default=0)
