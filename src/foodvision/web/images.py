"""Pictures of the operator's page: PNG encoding, false colours, detection boxes (web thread only)."""

from __future__ import annotations

import io
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["to_png", "colourise", "walnut_reject_png", "poultry_panels", "draw_boxes", "read_crop"]

#: display range of the compensated image (attenuation residual), as in the inspection report
RESIDUAL_RANGE = (-0.03, 0.15)
BOX_RGB = (0, 255, 255)


@lru_cache(maxsize=8)
def _lut(name: str) -> np.ndarray:
    import matplotlib

    return (matplotlib.colormaps[name](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)


def colourise(img: np.ndarray, cmap: str, vmin: float | None = None, vmax: float | None = None) -> np.ndarray:
    """Map a 2-D array to RGB through a matplotlib colour map.

    Parameters
    ----------
    img : ndarray, shape (h, w)
        Values; NaN shown as ``vmin``.
    cmap : str
        Matplotlib colour map name.
    vmin, vmax : float, optional
        Display range (default: the finite 1st and 99th percentiles).

    Returns
    -------
    ndarray of uint8, shape (h, w, 3)
    """
    a = np.asarray(img, np.float64)
    if a.ndim != 2:
        raise ValueError(f"img must be 2-D, got shape {a.shape}")
    fin = a[np.isfinite(a)]
    lo = float(vmin) if vmin is not None else (float(np.percentile(fin, 1)) if fin.size else 0.0)
    hi = float(vmax) if vmax is not None else (float(np.percentile(fin, 99)) if fin.size else 1.0)
    if not hi > lo:
        hi = lo + 1.0
    k = np.clip((np.nan_to_num(a, nan=lo) - lo) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
    return _lut(cmap)[k]


def to_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of a grey (h, w) or RGB (h, w, 3) uint8 image."""
    from PIL import Image

    a = np.ascontiguousarray(rgb)
    if a.dtype != np.uint8 or a.ndim not in (2, 3):
        raise ValueError(f"rgb must be uint8 (h, w) or (h, w, 3), got {a.dtype} {a.shape}")
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def walnut_reject_png(image: np.ndarray) -> bytes:
    """PNG of a walnut fragment's grey crop, at its own pixels (the page enlarges it)."""
    a = np.asarray(image)
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f"image must be a non-empty 2-D grey crop, got shape {a.shape}")
    return to_png(np.clip(a, 0, 255).astype(np.uint8))


def draw_boxes(rgb: np.ndarray, boxes: list[tuple[int, int, int, int]], colour=BOX_RGB, pad: int = 2) -> np.ndarray:
    """Draw rectangle outlines ``(r0, r1, c0, c1)`` (inclusive, pixels of ``rgb``) in place; returns ``rgb``."""
    h, w = rgb.shape[:2]
    for r0, r1, c0, c1 in boxes:
        r0, c0 = max(int(r0) - pad, 0), max(int(c0) - pad, 0)
        r1, c1 = min(int(r1) + pad, h - 1), min(int(c1) + pad, w - 1)
        if r1 < r0 or c1 < c0:
            continue
        rgb[r0, c0:c1 + 1] = colour
        rgb[r1, c0:c1 + 1] = colour
        rgb[r0:r1 + 1, c0] = colour
        rgb[r0:r1 + 1, c1] = colour
    return rgb


def read_crop(path: str | Path) -> dict[str, Any]:
    """The arrays of an inspector's product crop (``.npz``: A, D, residual, tick0, u0, ...)."""
    with np.load(Path(path)) as z:
        return {k: z[k] for k in z.files}


def product_boxes(product: dict, tick0: int, u0: int, step: int = 1) -> list[tuple[int, int, int, int]]:
    """Detection boxes of a product record in crop pixels (bbox = tick0, tick1, u0, u1 on the belt)."""
    out = []
    for d in product.get("detections") or []:
        a0, a1, b0, b1 = d["bbox"]
        out.append(((a0 - tick0) // step, (a1 - tick0) // step, (b0 - u0) // step, (b1 - u0) // step))
    return out


def poultry_panels(crop: dict[str, Any], product: dict, max_rows: int = 320) -> bytes:
    """PNG of a product: X-ray attenuation, range (path length) and compensated image, detections boxed.

    Rows are encoder ticks, columns detector pixels (as in the inspection report).
    """
    A, D, R = (np.asarray(crop[k], np.float32) for k in ("A", "D", "residual"))
    step = max(1, int(np.ceil(A.shape[0] / max_rows)))
    t0, u0 = int(crop["tick0"]), int(crop["u0"])
    panels = [colourise(A[::step, ::step], "gray_r"), colourise(D[::step, ::step], "viridis"),
              colourise(R[::step, ::step], "magma", *RESIDUAL_RANGE)]
    boxes = product_boxes(product, t0, u0, step)
    for p in panels:
        draw_boxes(p, boxes)
    gap = np.full((panels[0].shape[0], 4, 3), 255, np.uint8)
    return to_png(np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1))


class Strip:
    """The compensated X-ray image of the last ``window`` ticks, time running left to right.

    Parameters
    ----------
    window : int
        Ticks shown.
    step : int
        Ticks and detector pixels per image pixel (downsampling).
    """

    def __init__(self, window: int = 2400, step: int = 2) -> None:
        self.window = int(window)
        self.step = int(step)
        self.pieces: list[tuple[int, int, np.ndarray, list]] = []    # (tick0, u0, residual, boxes in belt px)
        self.last_tick = 0
        self.u_lo: int | None = None
        self.u_hi = 0
        self.version = 0

    def add(self, crop: dict[str, Any], product: dict) -> None:
        t0, u0 = int(crop["tick0"]), int(crop["u0"])
        R = np.asarray(crop["residual"], np.float32)
        boxes = [tuple(d["bbox"]) for d in product.get("detections") or []]
        self.pieces.append((t0, u0, R, boxes))
        self.last_tick = max(self.last_tick, t0 + R.shape[0])
        self.u_lo = u0 if self.u_lo is None else min(self.u_lo, u0)
        self.u_hi = max(self.u_hi, u0 + R.shape[1])
        lo = self.last_tick - self.window
        self.pieces = [p for p in self.pieces if p[0] + p[2].shape[0] > lo]
        self.version += 1

    def png(self) -> bytes | None:
        if not self.pieces:
            return None
        s = self.step
        lo = self.last_tick - self.window
        ulo = int(self.u_lo or 0)
        # (tick, u); NaN where no product is
        img = np.full((self.window // s, (self.u_hi - ulo) // s + 1), np.nan, np.float32)
        boxes = []
        for t0, u0, R, bx in self.pieces:
            sub = R[::s, ::s]
            r = (t0 - lo) // s
            c = (u0 - ulo) // s
            r0 = max(r, 0)
            part = sub[r0 - r:img.shape[0] - r, :img.shape[1] - c]
            img[r0:r0 + part.shape[0], c:c + part.shape[1]] = np.fmax(img[r0:r0 + part.shape[0],
                                                                          c:c + part.shape[1]], part)
            boxes += [((a0 - lo) // s, (a1 - lo) // s, (b0 - ulo) // s, (b1 - ulo) // s) for a0, a1, b0, b1 in bx]
        rgb = colourise(img, "magma", *RESIDUAL_RANGE)
        rgb[np.isnan(img)] = (24, 24, 32)
        draw_boxes(rgb, [b for b in boxes if b[1] >= 0], pad=3)
        return to_png(np.ascontiguousarray(rgb.transpose(1, 0, 2)))     # time left to right, detector pixel down
