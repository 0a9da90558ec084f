"""Features of the calibration model in the X-ray image: its faces and the pin shadows.

Section 4.5.2: the X-ray line-scan camera and the CCDs are triggered by the
same encoder pulse, so the tick at which a face of the model lies in the beam
plane, read from the X-ray image, selects the CCD calibration frames.

Faces.  After flat-fielding, the attenuated fraction of each line,
``a(k) = mean_c (1 - T[k, c]) / (1 - T_plateau[c])`` over the detector pixels
the model covers, rises from 0 to 1 where the leading (back) face enters the
beam slice and falls back where the front face leaves it.  The slice has the
thickness of one pitch, so a face exactly in the beam plane fills half of it:
the face tick is the sub-tick where ``a`` crosses 1/2 (linear interpolation),
rounded to the nearest tick to select a frame.

Pins.  Over the lines fully inside the model, ``-ln T`` is averaged, the
smooth acrylic background removed with a running median (which keeps the
model's lateral edges as steps), and each pin's shadow located by the
centroid of its peak: sub-pixel, and averaged over all lines crossing the
block (the per-line spread gives each shadow's standard error).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import find_peaks

from foodvision._validation import as_float_array
from foodvision.io.sources import flat_field

__all__ = ["FaceDetectionError", "PinShadowError", "FaceTicks", "PinShadows", "find_faces", "select_frames",
           "find_pin_shadows"]


class FaceDetectionError(RuntimeError):
    """The model's faces cannot be found in the X-ray image."""


class PinShadowError(RuntimeError):
    """A pin shadow is missing, extra or ambiguous."""


@dataclass
class FaceTicks:
    """Where the model's faces lie in the beam plane.

    Attributes
    ----------
    back, front : float
        Sub-tick of the back (leading) and front (trailing) face.
    profile : ndarray, shape (n_ticks,)
        Attenuated fraction ``a(k)`` of each line (1 inside the model).
    columns : ndarray of int
        Detector pixels covered by the model.
    first_tick : int
        Tick of line 0.
    """

    back: float
    front: float
    profile: np.ndarray
    columns: np.ndarray
    first_tick: int = 0

    def inside_lines(self, margin: int = 2) -> np.ndarray:
        """Line indices (0-based) fully inside the model, ``margin`` ticks away from each face."""
        lo = int(np.ceil(self.back - self.first_tick)) + margin
        hi = int(np.floor(self.front - self.first_tick)) - margin
        return np.arange(lo, hi + 1)


def find_faces(lines, dark, bright, *, first_tick: int = 0, min_attenuation: float = 0.2) -> FaceTicks:
    """Find the back and front faces of the calibration model in the raw X-ray lines.

    Parameters
    ----------
    lines : array_like, shape (n_ticks, n_pixels)
        Raw X-ray lines (one per encoder tick).
    dark, bright : array_like, shape (n_pixels,)
        Flat-field references.
    first_tick : int
        Encoder tick of line 0.
    min_attenuation : float
        A detector pixel belongs to the model if its plateau transmission is
        below ``1 - min_attenuation``.

    Returns
    -------
    FaceTicks

    Raises
    ------
    FaceDetectionError
        No model in the image, a face outside the recording, or a profile that
        does not rise and fall once.
    """
    L = as_float_array(lines, "lines", ndim=2)
    T = flat_field(L, dark, bright)
    n = T.shape[0]
    if n < 5:
        raise FaceDetectionError(f"X-ray image: only {n} lines; the calibration pass needs the whole model")
    tmin = np.percentile(T, 10, axis=0)  # plateau-ish transmission per pixel
    cols = np.flatnonzero(tmin < 1.0 - min_attenuation)
    if cols.size < 20:
        raise FaceDetectionError("X-ray image: the calibration model was not found (no detector pixel is "
                                 f"attenuated by more than {min_attenuation:.0%} in any line)")
    att = 1.0 - T[:, cols]
    cover = att.mean(axis=1)
    inside = cover > 0.5 * cover.max()
    plateau = np.median(att[inside], axis=0)
    prof = (att / np.where(plateau > 1e-6, plateau, 1.0)).mean(axis=1)
    above = prof >= 0.5
    idx = np.flatnonzero(above)
    if idx.size == 0:
        raise FaceDetectionError("X-ray image: the model's attenuation profile never reaches half its plateau")
    k0, k1 = int(idx[0]), int(idx[-1])
    if not above[k0:k1 + 1].all():
        raise FaceDetectionError(f"X-ray image: the model's profile drops inside the model (lines {k0}..{k1}): "
                                 "not one block crossing the beam")
    if k0 == 0:
        raise FaceDetectionError(f"X-ray image: the back face is already in the beam at the first line (tick "
                                 f"{first_tick}); start recording earlier")
    if k1 == n - 1:
        raise FaceDetectionError(f"X-ray image: the front face is still in the beam at the last line (tick "
                                 f"{first_tick + n - 1}); record longer")
    # linear interpolation of the 1/2 crossings
    back = (k0 - 1) + (0.5 - prof[k0 - 1]) / (prof[k0] - prof[k0 - 1])
    front = k1 + (prof[k1] - 0.5) / (prof[k1] - prof[k1 + 1])
    return FaceTicks(back=float(back + first_tick), front=float(front + first_tick), profile=prof,
                     columns=cols, first_tick=int(first_tick))


def select_frames(faces: FaceTicks, cameras: dict[str, dict]) -> dict[str, int]:
    """Calibration frame of each CCD: the tick nearest its face's crossing (A: front, B: back).

    Parameters
    ----------
    faces : FaceTicks
    cameras : dict
        ``{name: {"face": "front" | "back", ...}}`` (the public rig description's ``ccds``).

    Returns
    -------
    dict name -> tick
    """
    out = {}
    for name, c in cameras.items():
        face = c.get("face")
        if face not in ("front", "back"):
            raise ValueError(f"camera {name}: 'face' must be 'front' or 'back', got {face!r}")
        out[name] = int(np.floor(getattr(faces, face) + 0.5))
    return out


@dataclass
class PinShadows:
    """Pin shadows on the detector.

    Attributes
    ----------
    u : ndarray, shape (P,)
        Sub-pixel detector coordinate of each shadow, increasing.
    u_std : ndarray, shape (P,)
        Standard error of each (per-line spread / sqrt(n_lines)).
    contrast : ndarray, shape (P,)
        Peak extra attenuation (-ln T above background).
    n_lines : int
        Lines averaged.
    profile : ndarray, shape (n_pixels,)
        The background-removed mean profile.
    """

    u: np.ndarray
    u_std: np.ndarray
    contrast: np.ndarray
    n_lines: int
    profile: np.ndarray = field(repr=False)


def _centroids(prof: np.ndarray, peaks: np.ndarray, half: int) -> np.ndarray:
    out = np.empty(len(peaks))
    n = prof.shape[-1]
    for i, p in enumerate(peaks):
        lo, hi = max(0, p - half), min(n, p + half + 1)
        w = np.clip(prof[..., lo:hi], 0.0, None)
        x = np.arange(lo, hi)
        out[i] = (w * x).sum() / max(w.sum(), 1e-12)
    return out


def find_pin_shadows(lines, dark, bright, faces: FaceTicks, n_pins: int, *, margin: int = 2,
                     median_width: int = 25, half_window: int = 6) -> PinShadows:
    """Locate the shadows of the model's steel pins, sub-pixel, over all lines crossing the block.

    Parameters
    ----------
    lines, dark, bright : array_like
        Raw X-ray lines (n_ticks, n_pixels) and references (n_pixels,).
    faces : FaceTicks
        From :func:`find_faces`.
    n_pins : int
        Number of pins in the model's design.
    margin : int
        Lines skipped next to each face.
    median_width : int
        Width (px) of the running median that removes the acrylic background.
    half_window : int
        Half width (px) of the centroid window.

    Returns
    -------
    PinShadows

    Raises
    ------
    PinShadowError
        Fewer or more shadows than pins (a pin shadow lost, or a spurious one).
    """
    T = flat_field(as_float_array(lines, "lines", ndim=2), dark, bright)
    sel = faces.inside_lines(margin)
    sel = sel[(sel >= 0) & (sel < T.shape[0])]
    if sel.size < 3:
        raise PinShadowError(f"X-ray image: only {sel.size} lines lie inside the model between the faces at ticks "
                             f"{faces.back:.2f} and {faces.front:.2f}; pin shadows need at least 3")
    A = -np.log(T[sel].astype(np.float64))
    mean = A.mean(axis=0)
    hp = mean - median_filter(mean, size=median_width, mode="nearest")
    noise = 1.4826 * np.median(np.abs(hp - np.median(hp)))
    # the model's region only (its lateral edges leave residue outside)
    cols = faces.columns
    region = np.zeros_like(hp, dtype=bool)
    region[cols.min() + half_window: cols.max() - half_window + 1] = True
    peaks, props = find_peaks(np.where(region, hp, 0.0), height=max(10 * noise, 1e-3), distance=2 * half_window)
    if peaks.size > 0:
        strong = props["peak_heights"] > 0.25 * np.median(props["peak_heights"])
        peaks = peaks[strong]
    if peaks.size != n_pins:
        raise PinShadowError(f"X-ray image: found {peaks.size} pin shadows in lines {sel[0] + faces.first_tick}.."
                             f"{sel[-1] + faces.first_tick}, the model has {n_pins} pins "
                             f"({'a pin shadow is lost' if peaks.size < n_pins else 'spurious shadows'}); "
                             "check the model and the recording")
    u = _centroids(hp, peaks, half_window)
    hp_lines = A - median_filter(A, size=(1, median_width), mode="nearest")
    per_line = np.stack([_centroids(hp_lines[i], peaks, half_window) for i in range(len(sel))])
    u_std = per_line.std(axis=0, ddof=1) / np.sqrt(len(sel))
    return PinShadows(u=u, u_std=u_std, contrast=hp[peaks], n_lines=int(sel.size), profile=hp)
