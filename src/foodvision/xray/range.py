"""The range line: stripe rows through the look-up tables, four cameras fused on the detector grid.

Per CCD column the sub-pixel stripe row is mapped through LUT_POSITION (X-ray
detector coordinate u') and LUT_PATH (X-ray path length D, eq. 4.33-4.34) of
that camera (section 4.5.3, steps 1-4), interpolating linearly between the two
table rows around the sub-pixel row.  Each camera's (u', D) samples are
resampled onto the integer detector pixels by linear interpolation between
neighbouring columns (a segment is used only when its two columns are less
than ``max_gap`` detector pixels apart: a larger jump is an occlusion edge);
the cameras' values are averaged where they overlap.  Pixels no camera sees
(occluded by the fillet's own flank from every camera) are filled by linear
interpolation along the line when the gap is at most ``max_fill`` pixels and
flagged ``FILLED``; longer gaps stay NaN and are flagged ``UNKNOWN``.

Registration delay (laser sheet off the beam plane, chapter 7).  When the
laser sheet is not the X-ray beam plane, the belt point a CCD sees on the
stripe in frame k crosses the beam ``tick_offset`` ticks later (``RIG.luts.npz``
``<cam>_tick_offset = -Z_w / pitch`` of the sheet point, ``docs/conventions.md``).
:class:`RangeMapper` then carries one tick-offset table per camera (looked up
at the sub-pixel stripe row like the other tables), and
:class:`SheetRegistration` resamples each camera column's (u', D) samples
along the belt onto the X-ray ticks before the fusion, as a stream that holds
only the few frames the largest offset needs.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from foodvision.io.jsonfile import read_json
from foodvision.xray import _kernels as K

__all__ = ["MEASURED", "FILLED", "UNKNOWN", "RangeMapper", "SheetRegistration", "load_rig_luts",
           "read_rig_json", "sheet_tick_offsets"]

MEASURED, FILLED, UNKNOWN = 0, 1, 2


@dataclass(frozen=True, eq=False)
class RangeMapper:
    """LUTs of every CCD and the detector size; maps stripe rows to a fused range line.

    Parameters
    ----------
    luts : dict[str, (position, path)]
        Per camera, LUT_POSITION and LUT_PATH, float arrays of shape (rows, cols).
    n_pixels : int
        X-ray detector pixels.
    max_gap : float
        Largest u' step (detector pixels) between neighbouring CCD columns that
        is interpolated (larger: an occlusion edge).
    max_fill : int
        Longest gap (detector pixels) filled by interpolation along the line.
    tick_offsets : dict[str, ndarray (rows, cols)] or None
        Per camera, ``<cam>_tick_offset`` (ticks from a CCD frame to the X-ray
        line that sees the pixel's sheet point; NaN where the LUTs are NaN), as
        :func:`load_rig_luts` returns them for a misaligned laser sheet.  None
        (default): the sheet is the beam plane, frame k is registered with
        X-ray line k.  Used by :class:`SheetRegistration`; :meth:`range_lines`
        ignores it.

    References
    ----------
    Section 4.5.3 of the dissertation (LUT_POSITION, LUT_PATH); Tsai, R. Y. (1987), IEEE J. Robotics and
    Automation 3(4), 323-344, doi:10.1109/JRA.1987.1087109 (the CCD model behind the tables).
    """

    luts: dict
    n_pixels: int
    max_gap: float = 4.0
    max_fill: int = 60
    tick_offsets: dict | None = None

    def __post_init__(self) -> None:
        if not self.luts:
            raise ValueError("luts must hold at least one camera")
        clean = {}
        for name, pair in self.luts.items():
            pos, path = (np.ascontiguousarray(np.asarray(a, np.float64)) for a in pair)
            if pos.ndim != 2 or pos.shape != path.shape:
                raise ValueError(f"LUTs of camera {name!r} must be two 2-D arrays of one shape, got "
                                 f"{pos.shape} and {path.shape}")
            clean[name] = (pos, path)
        object.__setattr__(self, "luts", clean)
        if int(self.n_pixels) < 2:
            raise ValueError(f"n_pixels must be >= 2, got {self.n_pixels}")
        if self.tick_offsets is not None:
            if not isinstance(self.tick_offsets, dict):
                raise TypeError(f"tick_offsets must be a dict camera -> (rows, cols) array or None, "
                                f"got {type(self.tick_offsets).__name__}")
            taus = {}
            for name, tau in self.tick_offsets.items():
                if name not in clean:
                    raise ValueError(f"tick_offsets has camera {name!r} without LUTs; cameras: {sorted(clean)}")
                t = np.ascontiguousarray(np.asarray(tau, np.float64))
                if t.shape != clean[name][0].shape:
                    raise ValueError(f"tick_offsets of camera {name!r} must have the LUT shape "
                                     f"{clean[name][0].shape}, got {t.shape}")
                if np.isinf(t).any():
                    raise ValueError(f"tick_offsets of camera {name!r} must be finite or NaN")
                taus[name] = t
            missing = sorted(set(clean) - set(taus))
            if missing:
                raise ValueError(f"tick_offsets lacks camera(s) {missing}: give a table for every camera "
                                 f"(zeros for a camera whose sheet is the beam plane)")
            object.__setattr__(self, "tick_offsets", taus)

    @classmethod
    def from_rig(cls, rig_json, *, sheet_delay: bool = True, **kwargs) -> RangeMapper:
        """The mapper of a calibrated rig (``RIG.json`` path or dict): :func:`load_rig_luts` + tick offsets.

        ``kwargs`` go to the constructor (``max_gap``, ``max_fill``).
        """
        luts, info = load_rig_luts(rig_json, sheet_delay=sheet_delay)
        return cls(luts, info["n_pixels"], tick_offsets=info["tick_offsets"], **kwargs)

    @property
    def tick_offset_range(self) -> tuple[float, float]:
        """(min, max) of the tick-offset tables over their finite entries; (0, 0) without tables."""
        if not self.tick_offsets:
            return 0.0, 0.0
        vals = [t[np.isfinite(t)] for t in self.tick_offsets.values()]
        vals = [v for v in vals if v.size]
        if not vals:
            return 0.0, 0.0
        return float(min(v.min() for v in vals)), float(max(v.max() for v in vals))

    def map_camera_delay(self, name: str, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u', D, tick offset) per column for stripe rows (T, cols) of camera ``name`` (NaN where none).

        Needs ``tick_offsets``; the tick offset is interpolated in the
        sub-pixel row like LUT_POSITION and LUT_PATH.
        """
        if not self.tick_offsets:
            raise ValueError("this RangeMapper has no tick_offsets: build it with load_rig_luts() of a rig whose "
                             "laser sheet is known, or pass tick_offsets=")
        pos, path, r = self._camera_rows(name, rows)
        u = np.empty_like(r)
        d = np.empty_like(r)
        tau = np.empty_like(r)
        K.lut_columns(r, pos, path, u, d, self.tick_offsets[name], tau)
        return u, d, tau

    def fuse(self, samples: dict, n_lines: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Fuse per-camera (u', D) column samples into range lines (see :meth:`range_lines`).

        Parameters
        ----------
        samples : dict[str, (u, D)]
            Per camera two (T, cols) arrays (NaN: no sample).
        n_lines : int, optional
            T, required when ``samples`` is empty (every line is then ``UNKNOWN``).

        Returns
        -------
        D : ndarray (T, n_pixels); flag : ndarray (T, n_pixels) uint8
        """
        T = n_lines
        acc = cnt = None
        for name, (u, d) in samples.items():
            if T is None:
                T = u.shape[0]
            if u.shape[0] != T or d.shape != u.shape:
                raise ValueError(f"camera {name!r} has {u.shape[0]} frames, others {T}")
            if acc is None:
                acc = np.zeros((T, int(self.n_pixels)))
                cnt = np.zeros((T, int(self.n_pixels)))
            K.splat_range(np.ascontiguousarray(u), np.ascontiguousarray(d), float(self.max_gap), acc, cnt)
        if T is None:
            raise ValueError("samples is empty: give n_lines, or at least one camera's samples")
        if acc is None:
            acc = np.zeros((T, int(self.n_pixels)))
            cnt = np.zeros((T, int(self.n_pixels)))
        D = np.empty_like(acc)
        flag = np.empty(acc.shape, np.uint8)
        K.fill_gaps(acc, cnt, int(self.max_fill), D, flag)
        return D, flag

    def _camera_rows(self, name: str, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The LUTs of camera ``name`` and its stripe rows checked to be (T, cols) float64."""
        if name not in self.luts:
            raise KeyError(f"camera {name!r} has no LUTs; known: {sorted(self.luts)}")
        pos, path = self.luts[name]
        r = np.ascontiguousarray(np.asarray(rows, np.float64))
        if r.ndim != 2 or r.shape[1] != pos.shape[1]:
            raise ValueError(f"rows of camera {name!r} must have shape (T, {pos.shape[1]}), got {r.shape}")
        return pos, path, r

    def map_camera(self, name: str, rows) -> tuple[np.ndarray, np.ndarray]:
        """(u', D) per column for stripe rows (T, cols) of camera ``name`` (NaN where none)."""
        pos, path, r = self._camera_rows(name, rows)
        u = np.empty_like(r)
        d = np.empty_like(r)
        K.lut_columns(r, pos, path, u, d)
        return u, d

    def range_lines(self, rows_by_camera: dict) -> tuple[np.ndarray, np.ndarray]:
        """Fused range lines.

        Parameters
        ----------
        rows_by_camera : dict[str, ndarray (T, cols)]
            Sub-pixel stripe rows per camera (NaN: no stripe; a missing camera
            may be left out).

        Returns
        -------
        D : ndarray, shape (T, n_pixels)
            Path length (mm) on the detector grid; NaN where unknown.
        flag : ndarray, shape (T, n_pixels), uint8
            ``MEASURED``, ``FILLED`` or ``UNKNOWN``.
        """
        T = None
        acc = cnt = None
        for name, rows in rows_by_camera.items():
            u, d = self.map_camera(name, rows)
            if T is None:
                T = u.shape[0]
                acc = np.zeros((T, int(self.n_pixels)))
                cnt = np.zeros((T, int(self.n_pixels)))
            elif u.shape[0] != T:
                raise ValueError(f"camera {name!r} has {u.shape[0]} frames, others {T}")
            K.splat_range(u, d, float(self.max_gap), acc, cnt)
        if T is None:
            raise ValueError("rows_by_camera is empty: at least one camera's stripe rows are needed")
        D = np.empty_like(acc)
        flag = np.empty(acc.shape, np.uint8)
        K.fill_gaps(acc, cnt, int(self.max_fill), D, flag)
        return D, flag


class SheetRegistration:
    """Streaming registration of the range samples with the X-ray lines (the laser-sheet delay).

    With the laser sheet off the beam plane, the belt point camera column c
    sees in CCD frame k crosses the X-ray beam at tick ``k + tau`` (``tau`` the
    camera's tick-offset table at the stripe pixel).  For X-ray tick j this
    resamples each camera column's (u', D) series along the belt at ``j``:
    linear interpolation between the two frames whose ticks bracket ``j``
    (a sample exactly at ``j`` is copied, so ``tau = 0`` is the identity; at a
    stripe end or a dropped frame the nearest sample within half a tick is
    used, otherwise the column gives no sample), then fuses the cameras as
    :meth:`RangeMapper.range_lines` does.

    It is a stream of consecutive blocks with constant memory: X-ray tick j
    needs CCD frames up to ``j + lead`` (``lead = ceil(max(-tau))``: the sheet
    downstream of the beam) and back to ``j - back`` (``back = ceil(max(tau))``),
    so :meth:`push` of frames ``[k0, k1)`` returns the range lines of X-ray
    ticks ``[next_tick, k1 - lead)`` and keeps ``lead + back + 1`` frames per
    camera; :meth:`flush` returns the last ``lead`` ticks at the end of the
    stream (with the frames there are).

    Parameters
    ----------
    mapper : RangeMapper
        With ``tick_offsets`` (one table per camera).

    Attributes
    ----------
    lead, back : int
        Frames after / before an X-ray tick that its range line may need.
    next_tick : int or None
        The next X-ray tick :meth:`push` / :meth:`flush` will return.

    Notes
    -----
    The resampling is along the belt at a fixed camera column, i.e. in the
    time of one column's line-scan; a column's sample changes from frame to
    frame only as the surface under the stripe changes, so between two frames
    the linear interpolation errs by the surface curvature along the belt over
    one pitch (0.4 mm) -- far below the range noise except at a fillet's end,
    where the stripe may leave the meat between two frames.

    References
    ----------
    Chapter 7 of the dissertation (the laser plane and the X-ray beam plane assumed coplanar, an open
    problem); ``docs/inspection.md``, "Registration delay".
    """

    def __init__(self, mapper: RangeMapper) -> None:
        if not isinstance(mapper, RangeMapper):
            raise TypeError(f"mapper must be a RangeMapper, got {type(mapper).__name__}")
        if not mapper.tick_offsets:
            raise ValueError("mapper has no tick_offsets: a coplanar rig needs no registration delay "
                             "(use RangeMapper.range_lines)")
        self.mapper = mapper
        self.lo, self.hi = mapper.tick_offset_range
        self.lead = max(0, int(math.ceil(-self.lo)))
        self.back = max(0, int(math.ceil(self.hi)))
        self.cameras = list(mapper.luts)
        self._keep = self.lead + self.back + 1
        self._hist: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._h0 = 0
        self._k_end: int | None = None
        self.next_tick: int | None = None

    @property
    def expected_k0(self) -> int | None:
        """First frame the next :meth:`push` must bring (None: the stream is idle)."""
        return self._k_end

    def _append(self, rows_by_camera: dict, nt: int) -> None:
        """Map the new frames' rows through the LUTs straight into the history arrays (after the kept frames)."""
        for name in self.cameras:
            pos, path = self.mapper.luts[name]
            W = pos.shape[1]
            old = self._hist.get(name)
            nh = old[0].shape[0] if old is not None else 0
            arrs = tuple(np.empty((nh + nt, W)) for _ in range(3))
            if nh:
                for a, o in zip(arrs, old):
                    a[:nh] = o
            rows = rows_by_camera.get(name)
            r = None if rows is None else np.asarray(rows, np.float64)
            if r is not None and r.shape == (nt, W):
                K.lut_columns(np.ascontiguousarray(r), pos, path, arrs[0][nh:], arrs[1][nh:],
                              self.mapper.tick_offsets[name], arrs[2][nh:])
            else:  # a camera missing from the block, or a corrupt block of it: no samples there
                for a in arrs:
                    a[nh:] = np.nan
            self._hist[name] = arrs

    def _emit(self, j0: int, j1: int) -> tuple[int, np.ndarray, np.ndarray]:
        nj = max(0, j1 - j0)
        samples = {}
        for name, (u, d, tau) in self._hist.items():
            ou = np.empty((nj, u.shape[1]))
            od = np.empty((nj, u.shape[1]))
            if nj:
                K.register_columns(u, d, tau, self._h0, j0, ou, od)
            samples[name] = (ou, od)
        D, flag = self.mapper.fuse(samples, n_lines=nj)
        self.next_tick = j1
        return j0, D, flag

    def push(self, k0: int, k1: int, rows_by_camera: dict) -> tuple[int, np.ndarray, np.ndarray]:
        """Add CCD frames ``[k0, k1)``; return the range lines of the X-ray ticks now complete.

        Parameters
        ----------
        k0, k1 : int
            Frame (tick) range of the block; ``k0`` must continue the previous block.
        rows_by_camera : dict[str, ndarray (k1 - k0, cols)]
            Sub-pixel stripe rows (CCD px, NaN: no stripe).  A camera left out, None, or with rows of
            the wrong shape (a corrupt block) gives no samples for these frames.

        Returns
        -------
        j0 : int
            First X-ray tick of the returned lines.
        D, flag : ndarray, shape (n, n_pixels)
            Registered range lines of X-ray ticks ``[j0, j0 + n)``, ``n = k1 - lead - j0`` (may be 0).

        Raises
        ------
        ValueError
            When ``k0`` does not continue the stream: call :meth:`flush` first.
        """
        k0, k1 = int(k0), int(k1)
        if k1 < k0:
            raise ValueError(f"k1 must be >= k0, got [{k0}, {k1})")
        if self._k_end is not None and k0 != self._k_end:
            raise ValueError(f"blocks must be consecutive: expected k0 = {self._k_end}, got {k0}; "
                             "call flush() at a gap in the stream")
        nt = k1 - k0
        if self._k_end is None:
            self._h0 = k0
            self.next_tick = k0
            self._hist = {}
        self._append(rows_by_camera, nt)
        self._k_end = k1
        j0 = self.next_tick
        res = self._emit(j0, max(j0, k1 - self.lead))
        # keep only the frames later ticks can need
        first = max(self._h0, self.next_tick - self.back - 1)
        cut = first - self._h0
        if cut > 0:
            self._hist = {n: tuple(np.ascontiguousarray(a[cut:]) for a in v) for n, v in self._hist.items()}
            self._h0 = first
        return res

    def flush(self) -> tuple[int, np.ndarray, np.ndarray]:
        """The range lines of the ticks still pending (the last ``lead``); the stream may then restart."""
        if self._k_end is None:
            return 0, np.zeros((0, int(self.mapper.n_pixels))), np.zeros((0, int(self.mapper.n_pixels)), np.uint8)
        res = self._emit(self.next_tick, self._k_end)
        self._hist = {}
        self._k_end = None
        self.next_tick = None
        return res

    def register(self, rows_by_camera: dict, k0: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Registered range lines of a whole sequence of frames at once (push + flush).

        Parameters
        ----------
        rows_by_camera : dict[str, ndarray (T, cols)]
            Stripe rows of consecutive frames ``k0 .. k0 + T - 1``.

        Returns
        -------
        D, flag : ndarray, shape (T, n_pixels)
            Range lines on the X-ray lines ``k0 .. k0 + T - 1``.
        """
        if self._k_end is not None:
            raise ValueError("register() needs an idle stream: flush() the pending ticks first")
        T = {np.shape(r)[0] for r in rows_by_camera.values() if r is not None}
        if len(T) != 1:
            raise ValueError(f"every camera's rows must have the same number of frames, got {sorted(T)}")
        n = T.pop()
        _, D1, f1 = self.push(k0, k0 + n, rows_by_camera)
        _, D2, f2 = self.flush()
        return np.concatenate([D1, D2]), np.concatenate([f1, f2])


def sheet_tick_offsets(x_w, height, plane: dict, pitch_mm: float) -> np.ndarray:
    """Ticks from a CCD frame to the X-ray line that sees the sheet point (X_w, -height).

    Parameters
    ----------
    x_w, height : array_like
        X_w and height ``-Y_w`` (mm) of sheet points (e.g. the ``x_w`` and
        ``height`` LUTs of the laser-sheet cameras).
    plane : dict
        ``offset_mm``, ``tilt_x``, ``tilt_y`` (rad): the sheet
        ``Z_w = offset_mm + tan(tilt_y) X_w + tan(tilt_x) Y_w``.
    pitch_mm : float
        Encoder pitch (mm per tick).

    Returns
    -------
    ndarray
        ``-Z_w / pitch`` (``docs/conventions.md``), float64, NaN where the input is.
    """
    if not (isinstance(pitch_mm, (int, float, np.floating)) and math.isfinite(pitch_mm) and pitch_mm > 0):
        raise ValueError(f"pitch_mm must be a positive number (mm per tick), got {pitch_mm!r}")
    try:
        z0, a, b = float(plane["offset_mm"]), math.tan(float(plane["tilt_y"])), math.tan(float(plane["tilt_x"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"plane must have numeric 'offset_mm', 'tilt_x' and 'tilt_y', got {plane!r}") from exc
    z = z0 + a * np.asarray(x_w, np.float64) - b * np.asarray(height, np.float64)
    return -z / float(pitch_mm)


def _sheet_plane(rig: dict) -> tuple[dict | None, str]:
    """The laser-sheet plane a rig file knows and where it came from (None: the beam plane)."""
    ls = rig.get("laser_sheet")
    if isinstance(ls, dict) and ls.get("applied", True) and "offset_mm" in ls:
        plane, src = ls, "laser_sheet"
    elif isinstance(rig.get("laser"), dict):  # truth.json of the twin: the true sheet
        plane, src = rig["laser"], "laser"
    else:
        return None, "none"
    try:
        vals = [float(plane.get(k, 0.0)) for k in ("offset_mm", "tilt_x", "tilt_y")]
    except (TypeError, ValueError):
        raise ValueError(f"rig '{src}' must have numeric offset_mm, tilt_x, tilt_y, got {plane!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"rig '{src}' has non-finite sheet parameters {vals}")
    if not any(vals):
        return None, src
    return dict(zip(("offset_mm", "tilt_x", "tilt_y"), vals)), src


def lut_cameras(rig_json) -> dict:
    """The CCD cameras whose plane ``Z_w = 0`` is the laser sheet, as :func:`load_rig_luts` builds its tables from.

    Parameters
    ----------
    rig_json : path-like or dict
        ``RIG.json`` of ``rig calibrate`` (or the twin's ``truth.json``).

    Returns
    -------
    dict[str, TsaiCamera]
        RIG.json's ``ccd_laser_sheet`` cameras if present, else its ``ccd`` cameras (made to look
        at the rig's sheet when it knows one off the beam plane).
    """
    from foodvision.camera import TsaiCamera  # noqa: PLC0415

    rig = read_rig_json(rig_json)
    plane, _ = _sheet_plane(rig)
    cams = rig.get("ccd_laser_sheet") or rig["ccd"]
    to_sheet = plane is not None and not rig.get("ccd_laser_sheet")
    out = {}
    for name, d in cams.items():
        cam = TsaiCamera.from_dict(d)
        if to_sheet:
            from foodvision.rig.coplanarity import sheet_camera  # noqa: PLC0415

            cam = sheet_camera(cam, plane)
        out[name] = cam
    return out


def read_rig_json(rig_json) -> dict:
    """The calibrated rig as a dict: ``RIG.json`` (or the twin's ``truth.json``) read from a path, or a dict checked.

    Raises
    ------
    FileNotFoundError, ValueError, KeyError
        A missing file, invalid JSON, or no ``ccd`` / ``xray`` section.
    """
    where = f"rig file '{rig_json}'" if isinstance(rig_json, (str, os.PathLike)) else "rig JSON"
    if isinstance(rig_json, (str, os.PathLike)):
        rig = read_json(rig_json, "rig file", hint="run 'foodvision rig calibrate' first")
    else:
        rig = rig_json
    if not isinstance(rig, dict):
        raise ValueError(f"{where} must hold a JSON object (the output of 'rig calibrate'), got a "
                         f"{type(rig).__name__}: {str(rig)[:40]!r}")
    for k in ("ccd", "xray"):
        if k not in rig:
            raise KeyError(f"rig JSON lacks '{k}': expected the schema of 'rig calibrate' (ccd, xray)")
    for sect in ("ccd", "ccd_laser_sheet"):
        cams = rig.get(sect)
        if sect == "ccd_laser_sheet" and not cams:
            continue
        if not isinstance(cams, dict) or not cams or not all(isinstance(d, dict) for d in cams.values()):
            raise ValueError(f"{where}: '{sect}' must map camera names to calibrated cameras (objects), "
                             f"got {str(cams)[:60]!r}")
        for name, d in cams.items():
            _check_rig_numbers(d, f"{where}: {sect}.{name}")
    if not isinstance(rig["xray"], dict):
        raise ValueError(f"{where}: 'xray' must be an object (the line-scan camera), got {str(rig['xray'])[:60]!r}")
    _check_rig_numbers(rig["xray"], f"{where}: xray")
    return rig


_RIG_NUMBERS = ("f", "kappa1", "cx", "cy", "ncx", "nfx", "dx", "dy", "sx", "width", "height", "pixel_mm", "n_pixels")


def _check_rig_numbers(d: dict, where: str) -> None:
    """Every numeric field of a calibrated camera must be a finite number (``R``, ``T``: arrays of them)."""
    for k in _RIG_NUMBERS:
        if k in d:
            v = d[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{where}.{k} must be a finite number, got {v!r}; the rig file is damaged or "
                                 "hand-edited: re-run 'foodvision rig calibrate'")
    for k in ("R", "T"):
        if k in d:
            try:
                a = np.asarray(d[k], dtype=np.float64)
            except (TypeError, ValueError):
                a = None
            if a is None or a.size == 0 or not np.isfinite(a).all():
                raise ValueError(f"{where}.{k} must be an array of finite numbers, got {str(d[k])[:60]!r}")


def load_rig_luts(rig_json, image_shape=None, height_range_mm=(0.0, 60.0), *,
                  sheet_delay: bool = True) -> tuple[dict, dict]:
    """Build every CCD's LUTs from a calibrated rig (``RIG.json`` of ``rig calibrate``).

    Parameters
    ----------
    rig_json : path-like or dict
        ``{"ccd": {name: calib-tsai keys + ncx, nfx, dx, dy}, "xray": calib-linescan keys + pixel_mm}``.
    image_shape : (rows, cols), optional
        CCD image size; default each camera's ``height``/``width`` if present, else (480, 640).
    height_range_mm : (float, float)
        Belt region heights the tables cover.
    sheet_delay : bool
        Also build the tick-offset tables of a misaligned laser sheet (default).
        False gives the LUTs alone (the sheet-corrected cameras still, but frame
        k registered with X-ray line k): the pipeline without the delay.

    Returns
    -------
    luts : dict[str, (position, path)]
    info : dict
        ``n_pixels`` (from the rig if present, else 1280), ``pixel_mm``,
        ``ccd_source`` (``"ccd_laser_sheet"``, ``"ccd+laser"`` or ``"ccd"``),
        ``laser_sheet`` (the plane used, or None for the beam plane) and
        ``tick_offsets`` ({camera: (rows, cols) float64} or None): pass it to
        :class:`RangeMapper` (``RangeMapper(luts, info["n_pixels"],
        tick_offsets=info["tick_offsets"])``, or use :meth:`from_rig`).

    Notes
    -----
    The sheet is RIG.json's ``laser_sheet`` (estimated by ``rig calibrate``;
    its cameras are ``ccd_laser_sheet``), or, for the twin's ``truth.json``,
    the true ``laser`` (the LUT cameras are then the true ``ccd`` cameras made
    to look at that sheet with :func:`foodvision.rig.coplanarity.sheet_camera`).
    A sheet with offset and tilts exactly 0 is the beam plane: no tables
    (``tick_offsets`` None) and the LUTs of the plain cameras.  The tick
    offsets are ``RIG.luts.npz``'s ``<cam>_tick_offset``, recomputed from the
    plane and the sheet points of the LUTs (:func:`sheet_tick_offsets`).
    """
    from foodvision.camera import LineScanCamera, build_ccd_xray_luts  # noqa: PLC0415

    rig = read_rig_json(rig_json)
    xr = LineScanCamera.from_dict(rig["xray"])
    plane, plane_src = _sheet_plane(rig)
    luts = {}
    taus = {} if (plane is not None and sheet_delay) else None
    # a rig calibrated with the laser-sheet (coplanarity) correction stores the cameras whose plane
    # Z_w = 0 is the estimated sheet as ``ccd_laser_sheet`` (docs/rig.md); their LUTs are the
    # corrected ones.  Older files and truth.json have ``ccd`` only (truth.json: and the true ``laser``).
    sheet_cams = bool(rig.get("ccd_laser_sheet"))
    cams = rig.get("ccd_laser_sheet") or rig["ccd"]
    to_sheet = plane is not None and not sheet_cams
    if taus is not None:
        pitch = rig.get("pitch_mm")
        if pitch is None:
            raise KeyError("rig JSON lacks 'pitch_mm', needed for the laser sheet's tick offsets "
                           "(or pass sheet_delay=False)")
    lut_cams = lut_cameras(rig)
    for name, d in cams.items():
        cam = lut_cams[name]
        shape = image_shape or (int(d.get("height", 480)), int(d.get("width", 640)))
        lut = build_ccd_xray_luts(cam, xr, image_shape=shape, height_range_mm=height_range_mm)
        luts[name] = (lut.position, lut.path)
        if taus is not None:
            taus[name] = sheet_tick_offsets(lut.x_w, lut.height, plane, float(pitch))
    source = "ccd_laser_sheet" if sheet_cams else ("ccd+laser" if to_sheet else "ccd")
    return luts, {"n_pixels": int(rig["xray"].get("n_pixels", 1280)), "pixel_mm": xr.pixel_mm,
                  "ccd_source": source, "laser_sheet": rig["laser_sheet"] if "laser_sheet" in rig else plane,
                  "tick_offsets": taus}
