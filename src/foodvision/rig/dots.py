"""Dots of the calibration model in a CCD frame: detection and matching to the model's grid.

Detection (:func:`detect_dots`).  The model's face is bright, the printed dots
and the pin ends dark.  A grey closing (a disc larger than a dot) estimates
the face's local brightness; the *contrast* ``closing - image`` is
thresholded at half the local dot contrast; connected components give the
blobs and each centroid is the contrast-weighted mean (sub-pixel; Valkenburg
et al. 1994's centroid method, section 4.6.1).  Blobs touching the image border
(partial dots) are dropped; blobs are classed by area into dots, pin ends
(small) and rejects (too big or too elongated: merged or dirty).

Matching (:func:`match_grid`), without any help from the user:

1. the two lattice directions from the nearest-neighbour vectors of all dots;
2. growth from a seed dot: each matched dot predicts its four neighbours by
   extrapolating the step from the opposite neighbour (this follows
   perspective and lens distortion), the nearest blob within a fraction of
   the step is taken; missing dots leave holes that the growth walks around;
3. the integer lattice found is registered to the model's (column, row) by
   trying the 8 symmetries of the square lattice and every offset that keeps
   the matched dots on the model, and scoring each candidate by how many of
   the model's pins appear as pin-sized blobs at the predicted cell positions
   (a local homography of the surrounding dots).  The pins' pattern is not
   periodic, so exactly one candidate explains them; otherwise an error says
   the grid could not be registered.

References
----------
D. G. Bailey, "Sub-pixel estimation of local extrema", IVCNZ 2003; R. J.
Valkenburg, A. M. McIvor, P. W. Power, "An evaluation of subpixel feature
localisation methods for precision measurement", Proc. SPIE 2350, 1994,
doi:10.1117/12.189139.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from foodvision._validation import check_image_uint8

__all__ = ["Blobs", "GridMatch", "DotMatchError", "detect_dots", "match_grid"]


class DotMatchError(RuntimeError):
    """Dots cannot be detected or matched to the model in a frame."""


@dataclass
class Blobs:
    """Dark blobs of a frame.

    Attributes
    ----------
    xy : ndarray, shape (N, 2)
        Sub-pixel centroids (col, row).
    area : ndarray, shape (N,)
        Pixel areas.
    kind : ndarray of str, shape (N,)
        ``"dot"``, ``"pin"`` or ``"reject"``.
    elongation : ndarray, shape (N,)
        Ratio of the principal axes of the blob's second moments.
    """

    xy: np.ndarray
    area: np.ndarray
    kind: np.ndarray
    elongation: np.ndarray

    @property
    def dots(self) -> np.ndarray:
        return np.flatnonzero(self.kind == "dot")

    @property
    def pins(self) -> np.ndarray:
        return np.flatnonzero(self.kind == "pin")


def detect_dots(image, *, min_area: int = 6, closing_px: int = 41, min_contrast: float = 25.0) -> Blobs:
    """Detect the dark dots and pin ends of the calibration model with sub-pixel centroids.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8
        One CCD frame.
    min_area : int
        Smallest blob kept, pixels.
    closing_px : int
        Diameter of the closing disc (must exceed the largest dot's image), pixels.
    min_contrast : float
        Smallest face-minus-dot grey-level contrast considered a dot.

    Returns
    -------
    Blobs
    """
    img = check_image_uint8(image, "image").astype(np.float32)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (closing_px, closing_px))
    bg = cv2.morphologyEx(img, cv2.MORPH_CLOSE, k)
    contrast = bg - img
    mask = (contrast > np.maximum(min_contrast, 0.4 * bg)).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    H, W = img.shape
    xy, area, elong = [], [], []
    for i in range(1, n):
        x0, y0, w, h, a = stats[i]
        if a < min_area:
            continue
        if x0 <= 0 or y0 <= 0 or x0 + w >= W or y0 + h >= H:
            continue  # partial dot at the border
        xs, ys = max(0, x0 - 2), max(0, y0 - 2)
        xe, ye = min(W, x0 + w + 2), min(H, y0 + h + 2)
        lab = labels[ys:ye, xs:xe]
        own = cv2.dilate((lab == i).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        own &= (lab == 0) | (lab == i)
        c = contrast[ys:ye, xs:xe]
        peak = float(c[lab == i].max())
        wgt = np.where(own, np.clip(c - 0.1 * peak, 0.0, None), 0.0)
        s = wgt.sum()
        if s <= 0:
            continue
        yy, xx = np.mgrid[ys:ye, xs:xe]
        cx, cy = (wgt * xx).sum() / s, (wgt * yy).sum() / s
        m = lab == i
        px, py = xx[m] - cx, yy[m] - cy
        cov = np.cov(np.stack([px, py])) if m.sum() > 2 else np.eye(2)
        ev = np.linalg.eigvalsh(cov)
        xy.append((cx, cy))
        area.append(float(a))
        elong.append(float(np.sqrt(ev[1] / max(ev[0], 1e-9))))
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    area = np.asarray(area)
    elong = np.asarray(elong)
    kind = np.full(len(xy), "reject", dtype=object)
    if len(xy):
        big = area[area >= np.percentile(area, 50)]
        ref = float(np.median(big)) if big.size else float(np.median(area))
        kind[(area >= 0.45 * ref) & (area <= 2.2 * ref) & (elong < 3.0)] = "dot"
        kind[(area < 0.45 * ref) & (area >= min_area) & (elong < 3.0)] = "pin"
    return Blobs(xy=xy, area=area, kind=kind.astype(str), elongation=elong)


@dataclass
class GridMatch:
    """Dots and pins of one frame matched to the model.

    Attributes
    ----------
    pixels : ndarray, shape (K, 2)
        Extracted dot centroids (col, row).
    model_xy : ndarray, shape (K, 2)
        The matched dots' nominal (X_w, Y_w), mm.
    ids : ndarray, shape (K, 2) int
        (column, row) of each dot in the model's grid.
    pin_pixels : ndarray, shape (Q, 2)
    pin_ids : ndarray, shape (Q,) int
        Index of each matched pin in the model's pin list.
    symmetry : int
        Index of the lattice symmetry chosen (diagnostic).
    score : int
        Pins explained by the chosen registration; ``runner_up`` by the next best.
    unmatched : int
        Dot-sized blobs not on the grid.
    """

    pixels: np.ndarray
    model_xy: np.ndarray
    ids: np.ndarray
    pin_pixels: np.ndarray
    pin_ids: np.ndarray
    symmetry: int
    score: int
    runner_up: int
    unmatched: int
    notes: list = field(default_factory=list)


_SYM = [np.array(m) for m in ([[1, 0], [0, 1]], [[0, -1], [1, 0]], [[-1, 0], [0, -1]], [[0, 1], [-1, 0]],
                              [[-1, 0], [0, 1]], [[1, 0], [0, -1]], [[0, 1], [1, 0]], [[0, -1], [-1, 0]])]


def _lattice_directions(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tree = cKDTree(pts)
    _, nn = tree.query(pts, k=5)
    v = (pts[nn[:, 1:]] - pts[:, None, :]).reshape(-1, 2)
    ang = np.mod(np.arctan2(v[:, 1], v[:, 0]), np.pi)
    hist, edges = np.histogram(ang, bins=90, range=(0, np.pi))
    hist = hist + np.roll(hist, 1) + np.roll(hist, -1)
    a1 = edges[np.argmax(hist)] + np.pi / 180
    d = np.abs(np.angle(np.exp(2j * (ang - a1)))) / 2  # angular distance mod pi
    hist2 = hist.copy()
    centres = edges[:-1] + np.pi / 180
    far = np.abs(np.angle(np.exp(2j * (centres - a1)))) / 2 > np.radians(30)
    hist2[~far] = 0
    a2 = centres[np.argmax(hist2)]
    d2 = np.abs(np.angle(np.exp(2j * (ang - a2)))) / 2

    def basis(sel_d, a):
        sel = v[sel_d < np.radians(12)]
        sgn = np.sign(sel @ np.array([np.cos(a), np.sin(a)]))
        sel = sel * sgn[:, None]
        L = np.hypot(*sel.T)
        sel = sel[L < 1.5 * np.median(L)]
        return np.median(sel, axis=0)

    return basis(d, a1), basis(d2, a2)


def _grow(pts: np.ndarray, e1: np.ndarray, e2: np.ndarray, tol: float) -> dict[tuple[int, int], int]:
    tree = cKDTree(pts)
    seed = int(np.argmin(np.hypot(*(pts - np.median(pts, axis=0)).T)))
    assigned: dict[tuple[int, int], int] = {(0, 0): seed}
    used = {seed: (0, 0)}
    q = deque([(0, 0)])
    steps = [((1, 0), e1), ((-1, 0), -e1), ((0, 1), e2), ((0, -1), -e2)]
    while q:
        ij = q.popleft()
        p = pts[assigned[ij]]
        for (di, dj), e in steps:
            nb = (ij[0] + di, ij[1] + dj)
            if nb in assigned:
                continue
            back = (ij[0] - di, ij[1] - dj)
            v = p - pts[assigned[back]] if back in assigned else e
            # also use the step of a side neighbour's matching edge if available
            pred = p + v
            d, k = tree.query(pred)
            if d < tol * np.hypot(*v) and k not in used:
                assigned[nb] = int(k)
                used[int(k)] = nb
                q.append(nb)
    return assigned


def _homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    if len(src) < 4:
        return None
    Hm, _ = cv2.findHomography(src.astype(np.float64), dst.astype(np.float64), 0)
    return Hm


def _apply_h(Hm: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = Hm @ np.array([p[0], p[1], 1.0])
    return q[:2] / q[2]


def match_grid(blobs: Blobs, model: dict, *, camera: str = "?", tick: int = -1, min_dots: int = 12,
               tol: float = 0.3) -> GridMatch:
    """Match detected blobs to the calibration model's dot grid and pins.

    Parameters
    ----------
    blobs : Blobs
        From :func:`detect_dots`.
    model : dict
        The model's design (``calibration_model`` of the recording manifest):
        ``dot_x0``, ``dot_y0``, ``dot_pitch``, ``n_cols``, ``n_rows``, ``pins``.
    camera, tick : str, int
        Named in error messages.
    min_dots : int
        Fewest matched dots accepted.
    tol : float
        Search radius for a predicted neighbour, as a fraction of the local step.

    Returns
    -------
    GridMatch

    Raises
    ------
    DotMatchError
        Too few dots, or a grid that cannot be registered unambiguously.
    """
    where = f"camera {camera}, frame (tick) {tick}"
    di = blobs.dots
    if di.size < min_dots:
        raise DotMatchError(f"{where}: only {di.size} dot-like blobs found, need at least {min_dots}; is the "
                            "model in view and lit, and is this the calibration frame?")
    pts = blobs.xy[di]
    e1, e2 = _lattice_directions(pts)
    assigned = _grow(pts, e1, e2, tol)
    if len(assigned) < min_dots:
        raise DotMatchError(f"{where}: only {len(assigned)} dots form a connected grid, need at least {min_dots}")
    lat = np.array(list(assigned.keys()), dtype=np.int64)
    idx = np.array(list(assigned.values()), dtype=np.int64)
    img = pts[idx]
    # global consistency: drop dots far from a lattice homography
    Hm, inl = cv2.findHomography(lat.astype(np.float64), img, cv2.RANSAC, 0.2 * np.hypot(*e1))
    if Hm is None:
        raise DotMatchError(f"{where}: the matched dots do not fit a plane lattice")
    keep = inl.ravel().astype(bool)
    lat, idx, img = lat[keep], idx[keep], img[keep]
    lut = {tuple(l): k for k, l in enumerate(lat)}

    ncol, nrow = int(model["n_cols"]), int(model["n_rows"])
    x0, y0, pitch = float(model["dot_x0"]), float(model["dot_y0"]), float(model["dot_pitch"])
    pins = np.asarray(model.get("pins", []), dtype=np.float64).reshape(-1, 2)
    pin_frac = np.column_stack([(pins[:, 0] - x0) / pitch, (y0 - pins[:, 1]) / pitch])
    pin_pts = blobs.xy[blobs.pins]
    pin_tree = cKDTree(pin_pts) if len(pin_pts) else None
    step = float(np.hypot(*e1) + np.hypot(*e2)) / 2

    def predict(frac_lat: np.ndarray) -> np.ndarray | None:
        base = np.floor(frac_lat).astype(int)
        src, dst = [], []
        for a in range(-1, 3):
            for b in range(-1, 3):
                key = (base[0] + a, base[1] + b)
                if key in lut:
                    src.append(key)
                    dst.append(img[lut[key]])
        if len(src) < 4:
            return None
        src = np.asarray(src, float)
        near = np.argsort(np.hypot(*(src - frac_lat).T))[:max(4, min(len(src), 9))]
        Hl = _homography(src[near], np.asarray(dst)[near])
        return None if Hl is None else _apply_h(Hl, frac_lat)

    candidates = []
    for si, S in enumerate(_SYM):
        cr = lat @ S.T  # (col, row) up to an offset
        lo, hi = cr.min(axis=0), cr.max(axis=0)
        for c0 in range(-lo[0], ncol - hi[0]):
            for r0 in range(-lo[1], nrow - hi[1]):
                off = np.array([c0, r0])
                Sinv = S.T  # orthogonal
                matched = []
                for p, fr in enumerate(pin_frac):
                    fl = Sinv @ (fr - off)
                    if pin_tree is None:
                        break
                    pred = predict(fl)
                    if pred is None:
                        continue
                    d, k = pin_tree.query(pred)
                    if d < 0.2 * step:
                        matched.append((p, int(k)))
                candidates.append((len(matched), si, off, matched))
    if not candidates:
        raise DotMatchError(f"{where}: the grid of {len(lat)} matched dots is larger than the model's "
                            f"{ncol} x {nrow} grid")
    candidates.sort(key=lambda c: -c[0])
    best = candidates[0]
    runner = candidates[1][0] if len(candidates) > 1 else 0
    if best[0] < 2 or best[0] - runner < 2:
        raise DotMatchError(f"{where}: cannot register the dot grid to the model: best registration explains "
                            f"{best[0]} pins, the next {runner}; need at least 2 pins visible and a margin of 2")
    _, si, off, matched = best
    S = _SYM[si]
    ids = lat @ S.T + off
    model_xy = np.column_stack([x0 + ids[:, 0] * pitch, y0 - ids[:, 1] * pitch])
    pin_ids = np.array([m[0] for m in matched], dtype=int)
    pin_px = pin_pts[[m[1] for m in matched]] if matched else np.zeros((0, 2))
    return GridMatch(pixels=img, model_xy=model_xy, ids=ids, pin_pixels=pin_px, pin_ids=pin_ids, symmetry=si,
                     score=best[0], runner_up=runner, unmatched=int(di.size - len(idx)))
