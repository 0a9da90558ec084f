"""Recordings of the X-ray + laser line: one on-disk format for the twin and a real line.

Layout (``docs/recording.md`` is the reference)::

    REC/
      manifest.json                 format, version, rig (public), model, segments
      truth.json                    simulator only; no pipeline reads it
      <segment>/xray.tif            uint16, (n_ticks, n_pixels): one X-ray line per tick
      <segment>/xray_dark.tif       uint16, (n_pixels,): dark reference line
      <segment>/xray_bright.tif     uint16, (n_pixels,): bright (flat-field) reference line
      <segment>/ccd_<CAM>.tif       uint8, (n_ticks, H, W): one frame per tick (TIFF stack)

A segment is a run of consecutive encoder ticks of one *kind*.  This module
writes and reads kind ``"frames"`` (full CCD frames, the calibration pass);
other kinds (e.g. the production line's stripe profiles) register a reader
with :func:`register_segment_kind` and add their own files in their folder.

Writing is atomic at the recording level: everything goes into a hidden
temporary folder that is renamed onto ``REC`` when :meth:`RecordingWriter.close`
succeeds; an existing ``REC`` is an error unless ``overwrite=True``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tifffile

from foodvision.io.atomic import atomic_write_json

__all__ = ["RECORDING_FORMAT", "RECORDING_VERSION", "RecordingWriter", "Recording", "FramesSegment",
           "SegmentWriter", "MissingFrameError", "RecordingFormatError", "register_segment_kind", "ROW_SCALE",
           "ROW_MISSING", "encode_rows", "decode_rows", "manifest_file", "segment_ticks", "read_tiff"]

RECORDING_FORMAT = "foodvision-recording"
RECORDING_VERSION = 1

#: Stripe rows of a ``"profiles"`` segment are stored as uint16 in 1/ROW_SCALE pixel
#: (``docs/recording.md``, "Fillet pass"); ROW_MISSING marks a column without stripe.
ROW_SCALE = 64
ROW_MISSING = 65535


class RecordingFormatError(ValueError):
    """A recording on disk does not follow the format (names the file and what is wrong)."""


class MissingFrameError(LookupError):
    """A CCD frame or X-ray line that was asked for is not in the recording (names camera and tick)."""

    def __init__(self, camera: str, tick: int, reason: str) -> None:
        super().__init__(f"camera {camera}, frame (tick) {tick}: {reason}")
        self.camera = camera
        self.tick = tick


# ============================================================================= manifest checks
def manifest_file(root: str | os.PathLike, rel: Any, what: str) -> Path:
    """Resolve a path named in a recording's manifest, refusing anything outside the recording.

    Parameters
    ----------
    root : path-like
        The recording folder.
    rel : str
        The path as the manifest gives it: relative to ``root``, with ``/`` separators.
    what : str
        What the path is, for the message (e.g. ``"segment 'calibration' key 'xray'"``).

    Returns
    -------
    Path
        ``root / rel``, which resolves (symbolic links followed) inside ``root`` to an existing
        regular file.

    Raises
    ------
    RecordingFormatError
        ``rel`` is not a string, is absolute, leaves the recording (``..`` or a symbolic link
        pointing out), is missing, or is not a regular file (a folder, a device such as
        ``/dev/zero``, a FIFO).  The file is never opened, so no byte of it is printed.
    """
    root = Path(root)
    if not isinstance(rel, str) or not rel:
        raise RecordingFormatError(f"recording '{root}': {what} must be a relative file path (string), "
                                   f"got {rel!r}")
    if os.path.isabs(rel) or rel.startswith(("/", "\\")) or (len(rel) > 1 and rel[1] == ":"):
        raise RecordingFormatError(f"recording '{root}': {what} is the absolute path {rel!r}; a manifest may only "
                                   "name files inside the recording, relative to its folder")
    p = root / rel
    try:
        real = p.resolve(strict=False)
        inside = real.is_relative_to(root.resolve(strict=False))
    except (OSError, RuntimeError) as exc:  # symlink loop
        raise RecordingFormatError(f"recording '{root}': {what} {rel!r} cannot be resolved ({exc})") from None
    if not inside:
        raise RecordingFormatError(f"recording '{root}': {what} {rel!r} resolves to '{real}', outside the "
                                   "recording; a manifest may only name files inside its folder")
    if not p.exists():
        raise RecordingFormatError(f"recording '{root}': file '{rel}' named in the manifest ({what}) is missing")
    if not p.is_file():
        raise RecordingFormatError(f"recording '{root}': {what} {rel!r} is not a regular file (a folder, device "
                                   "or pipe); a manifest may only name regular files")
    return p


def _manifest_int(root: Path, entry: dict[str, Any], key: str, *, minimum: int, meaning: str) -> int:
    """``entry[key]`` as an int >= ``minimum``, or a :class:`RecordingFormatError` that says what the key is."""
    name = entry.get("name")
    if key not in entry:
        raise RecordingFormatError(f"{root / 'manifest.json'}: segment {name!r} lacks '{key}' ({meaning}); "
                                   "the manifest is incomplete: re-record or restore it")
    v = entry[key]
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise RecordingFormatError(f"{root / 'manifest.json'}: segment {name!r} has '{key}' = {v!r}; it must be an "
                                   f"integer >= {minimum} ({meaning})")
    return v


def segment_ticks(root: str | os.PathLike, entry: dict[str, Any]) -> tuple[int, int, set[int]]:
    """Check a segment entry's ``first_tick``, ``n_ticks`` and ``dropped_lines``.

    Parameters
    ----------
    root : path-like
        The recording folder (for messages).
    entry : dict
        The segment's manifest entry.

    Returns
    -------
    first_tick, n_ticks : int
        ``first_tick >= 0`` (encoder counts start at 0), ``n_ticks >= 1``.
    dropped_lines : set of int
        Ticks whose X-ray line was dropped; each an integer tick of the segment.

    Raises
    ------
    RecordingFormatError
        Naming the key, what it means and the value found.
    """
    root = Path(root)
    first = _manifest_int(root, entry, "first_tick", minimum=0, meaning="the encoder count of the segment's "
                          "first tick")
    n = _manifest_int(root, entry, "n_ticks", minimum=1, meaning="the number of encoder ticks the segment holds")
    dl = entry.get("dropped_lines", [])
    bad = None if isinstance(dl, list) else dl
    if bad is None:
        bad = next((t for t in dl if isinstance(t, bool) or not isinstance(t, int)
                    or not first <= t < first + n), None)
    if bad is not None or (isinstance(dl, list) and len(set(dl)) != len(dl)):
        raise RecordingFormatError(f"{root / 'manifest.json'}: segment {entry.get('name')!r} has 'dropped_lines' "
                                   f"with {bad!r}; it must be a list of distinct integer ticks in "
                                   f"{first}..{first + n - 1} (the segment's ticks)")
    return first, n, set(dl)


def read_tiff(root: str | os.PathLike, path: Path, *, memmap: bool = False) -> np.ndarray:
    """Read a TIFF of a recording; a truncated or corrupt file raises :class:`RecordingFormatError` naming it
    (relative to the recording ``root``); ``memmap`` maps an uncompressed file instead of reading it."""
    root = Path(root)
    name = path.relative_to(root) if path.is_relative_to(root) else path
    if memmap:
        try:
            return tifffile.memmap(path, mode="r")
        except (ValueError, OSError):
            pass  # compressed or non-contiguous: read it whole
    try:
        return tifffile.imread(path)
    except Exception as exc:  # tifffile raises ValueError, TiffFileError, struct.error, ... on bad files
        raise RecordingFormatError(f"recording '{root}': file '{name}' is corrupt or truncated "
                                   f"({type(exc).__name__}: {str(exc)[:200]}); re-record or restore it") from None


# ============================================================================= stripe-row codec
def encode_rows(row: np.ndarray) -> np.ndarray:
    """Float stripe rows -> the uint16 fixed point of a ``"profiles"`` segment.

    Parameters
    ----------
    row : array_like of float
        Sub-pixel CCD rows (pixels, any shape); NaN, negative or too large
        (``>= (ROW_MISSING - 1) / ROW_SCALE``) values mean "no stripe".

    Returns
    -------
    ndarray of uint16, the shape of ``row``
        ``rint(row * ROW_SCALE)`` (1/64 pixel), :data:`ROW_MISSING` where there is no stripe.

    Examples
    --------
    >>> encode_rows([1.5, float("nan")]).tolist()
    [96, 65535]
    """
    r = np.asarray(row, dtype=np.float64)
    ok = np.isfinite(r) & (r >= 0) & (r < (ROW_MISSING - 1) / ROW_SCALE)
    out = np.full(r.shape, ROW_MISSING, np.uint16)
    out[ok] = np.rint(r[ok] * ROW_SCALE).astype(np.uint16)
    return out


def decode_rows(code: np.ndarray, scale: int = ROW_SCALE, missing: int = ROW_MISSING) -> np.ndarray:
    """uint16 fixed-point stripe rows -> float CCD rows (NaN where ``missing``), the inverse of :func:`encode_rows`.

    Parameters
    ----------
    code : array_like of int
        Stored rows (any shape).
    scale : int
        Codes per pixel (the segment's ``row_scale``).
    missing : int
        Code of a column without stripe (the segment's ``row_missing``).

    Returns
    -------
    ndarray of float64, the shape of ``code``
        Rows in CCD pixels; NaN where ``code == missing``.

    Examples
    --------
    >>> decode_rows([96, 65535]).tolist()
    [1.5, nan]
    """
    c = np.asarray(code)
    out = c.astype(np.float64) / scale
    out[c == missing] = np.nan
    return out


# ============================================================================= writing


class SegmentWriter:
    """Writes one ``"frames"`` segment; obtained from :meth:`RecordingWriter.segment`.

    Call :meth:`add_tick` once per encoder tick, in order.
    """

    def __init__(self, folder: Path, name: str, first_tick: int, cameras: dict[str, tuple[int, int]],
                 n_pixels: int) -> None:
        self.folder = folder
        self.name = name
        self.first_tick = int(first_tick)
        self.cameras = dict(cameras)
        self.n_pixels = int(n_pixels)
        self._lines: list[np.ndarray] = []
        self._dropped: dict[str, list[int]] = {c: [] for c in cameras}
        self._dropped_lines: list[int] = []
        self._refs: dict[str, np.ndarray] = {}
        self._tw = {c: tifffile.TiffWriter(folder / f"ccd_{c}.tif") for c in cameras}
        self._n = 0
        self.meta: dict[str, Any] = {}

    @property
    def next_tick(self) -> int:
        return self.first_tick + self._n

    def set_references(self, dark: np.ndarray, bright: np.ndarray) -> None:
        """Store the X-ray dark and bright reference lines (uint16, (n_pixels,))."""
        for nm, v in (("dark", dark), ("bright", bright)):
            v = np.asarray(v)
            if v.shape != (self.n_pixels,) or v.dtype != np.uint16:
                raise ValueError(f"{nm} reference must be uint16 of shape ({self.n_pixels},), got {v.dtype} {v.shape}")
            self._refs[nm] = v

    def add_tick(self, xray_line: np.ndarray | None, frames: dict[str, np.ndarray | None]) -> int:
        """Append one tick: its X-ray line (uint16) and one frame per camera (uint8; None = dropped)."""
        tick = self.next_tick
        line_dropped = xray_line is None
        if line_dropped:
            xray_line = np.zeros(self.n_pixels, np.uint16)
        xray_line = np.asarray(xray_line)
        if xray_line.shape != (self.n_pixels,) or xray_line.dtype != np.uint16:
            raise ValueError(f"xray_line at tick {tick} must be uint16 of shape ({self.n_pixels},), "
                             f"got {xray_line.dtype} {xray_line.shape}")
        unknown = set(frames) - set(self.cameras)
        if unknown:
            raise ValueError(f"frames for unknown camera(s) {sorted(unknown)} at tick {tick}; "
                             f"this segment records {sorted(self.cameras)}")
        checked = {}
        for cam, (h, w) in self.cameras.items():
            fr = frames.get(cam)
            if fr is None:
                checked[cam] = None
                continue
            fr = np.asarray(fr)
            if fr.shape != (h, w) or fr.dtype != np.uint8:
                raise ValueError(f"frame of camera {cam} at tick {tick} must be uint8 of shape ({h}, {w}), "
                                 f"got {fr.dtype} {fr.shape}")
            checked[cam] = fr
        # everything validated: write
        if line_dropped:
            self._dropped_lines.append(tick)
        self._lines.append(xray_line)
        for cam, (h, w) in self.cameras.items():
            fr = checked[cam]
            if fr is None:
                self._dropped[cam].append(tick)
                fr = np.zeros((h, w), np.uint8)
            self._tw[cam].write(fr, contiguous=True, photometric="minisblack")
        self._n += 1
        return tick

    def close(self) -> dict[str, Any]:
        for tw in self._tw.values():
            tw.close()
        if self._n == 0:
            raise ValueError(f"segment '{self.name}' has no ticks")
        if set(self._refs) != {"dark", "bright"}:
            raise ValueError(f"segment '{self.name}' lacks X-ray reference lines: call set_references(dark, bright)")
        tifffile.imwrite(self.folder / "xray.tif", np.stack(self._lines), photometric="minisblack")
        tifffile.imwrite(self.folder / "xray_dark.tif", self._refs["dark"][None], photometric="minisblack")
        tifffile.imwrite(self.folder / "xray_bright.tif", self._refs["bright"][None], photometric="minisblack")
        return {"name": self.name, "kind": "frames", "first_tick": self.first_tick, "n_ticks": self._n,
                "xray": f"{self.name}/xray.tif", "xray_dark": f"{self.name}/xray_dark.tif",
                "xray_bright": f"{self.name}/xray_bright.tif",
                "ccd": {c: f"{self.name}/ccd_{c}.tif" for c in self.cameras},
                "ccd_shape": {c: list(s) for c, s in self.cameras.items()},
                "dropped_frames": {c: v for c, v in self._dropped.items() if v},
                "dropped_lines": self._dropped_lines, "meta": self.meta}


class RecordingWriter:
    """Write a recording folder atomically.

    Parameters
    ----------
    path : path-like
        The recording folder ``REC`` to create.
    rig : dict
        The public rig description (what a real line knows: sensor constants,
        detector pitch, encoder pitch...; see ``RigDescription.public``).
    model : dict or None
        The calibration model's design (dot grid, pins), if the recording holds a calibration pass.
    overwrite : bool
        Replace an existing ``REC``.  Default False: an existing folder is an error.

    Examples
    --------
    >>> with RecordingWriter(out, rig_public, model) as w:          # doctest: +SKIP
    ...     seg = w.segment("calibration", cameras={"A1": (480, 640)}, n_pixels=1280)
    ...     seg.set_references(dark, bright); seg.add_tick(line, {"A1": frame})
    """

    def __init__(self, path: str | os.PathLike, rig: dict[str, Any], model: dict[str, Any] | None = None, *,
                 overwrite: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"recording '{self.path}' already exists: pass overwrite=True (--force) to "
                                  "replace it, or choose another --out")
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.exists():
            raise FileNotFoundError(f"folder '{parent}' for recording '{self.path.name}' does not exist")
        self.overwrite = overwrite
        #: hidden partial folders of writers of this recording that died (killed), removed on this start
        self.removed_stale = remove_stale_partials(self.path)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".partial", dir=parent))
        os.chmod(self.tmp, 0o777 & ~_umask())
        (self.tmp / _OWNER_FILE).write_text(json.dumps(_owner()) + "\n")
        self.manifest: dict[str, Any] = {"format": RECORDING_FORMAT, "format_version": RECORDING_VERSION,
                                         "rig": rig, "calibration_model": model, "segments": []}
        self._open: SegmentWriter | None = None
        self._extra: dict[str, Any] = {}
        self.closed = False

    def segment(self, name: str, *, cameras: dict[str, tuple[int, int]], n_pixels: int,
                first_tick: int = 0) -> SegmentWriter:
        """Start a ``"frames"`` segment (closing the previous one)."""
        self._close_segment()
        if any(s["name"] == name for s in self.manifest["segments"]):
            raise ValueError(f"segment '{name}' already written in this recording")
        folder = self.tmp / name
        folder.mkdir()
        self._open = SegmentWriter(folder, name, first_tick, cameras, n_pixels)
        return self._open

    def add_segment_entry(self, entry: dict[str, Any]) -> Path:
        """Register a segment of another kind written by its own writer; returns its folder (create files there)."""
        self._close_segment()
        for k in ("name", "kind", "first_tick", "n_ticks"):
            if k not in entry:
                raise KeyError(f"segment entry lacks '{k}'")
        folder = self.tmp / entry["name"]
        folder.mkdir(exist_ok=True)
        self.manifest["segments"].append(dict(entry))
        return folder

    def segment_folder(self, name: str) -> Path:
        """The temporary folder of a segment (to write extra files of other segment kinds)."""
        folder = self.tmp / name
        folder.mkdir(exist_ok=True)
        return folder

    def write_json(self, name: str, obj: Any) -> Path:
        """Write an extra JSON file (e.g. ``truth.json``) into the recording."""
        return atomic_write_json(self.tmp / name, obj)

    def _close_segment(self) -> None:
        if self._open is not None:
            self.manifest["segments"].append(self._open.close())
            self._open = None

    def close(self) -> Path:
        """Finish: write the manifest and move the folder into place."""
        if self.closed:
            return self.path
        self._close_segment()
        (self.tmp / _OWNER_FILE).unlink(missing_ok=True)
        atomic_write_json(self.tmp / "manifest.json", self.manifest)
        if self.path.exists():
            if not self.overwrite:
                raise FileExistsError(f"recording '{self.path}' appeared while writing; not overwriting it "
                                      f"(the new one is left in '{self.tmp}')")
            old = self.path.with_name(f".{self.path.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(self.path, old)
            os.replace(self.tmp, self.path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self.tmp, self.path)
        self.closed = True
        return self.path

    def abort(self) -> None:
        """Discard everything written so far (also when closing the open files fails, e.g. on a full disk)."""
        import contextlib

        if self._open is not None:
            for tw in self._open._tw.values():
                with contextlib.suppress(Exception):
                    tw.close()
            self._open = None
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.closed = True

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


_OWNER_FILE = ".writer.json"


def _umask() -> int:
    from foodvision.io.atomic import default_file_mode

    return 0o666 & ~default_file_mode()


def _owner() -> dict[str, Any]:
    import socket
    import time

    return {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def remove_stale_partials(path: str | os.PathLike) -> list[Path]:
    """Remove the hidden ``.REC.*.partial`` folders beside ``path`` left by writers that died; return them.

    A partial folder names its writer (``.writer.json``: pid, host, start time); it is removed only if
    that writer ran on this host and its process is gone.  Each removal is logged at WARNING.  A partial
    folder without that file (written before it existed) or of a live writer is left alone.
    """
    import logging
    import socket

    from foodvision.io.lock import pid_alive

    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    removed = []
    for d in sorted(parent.glob(f".{path.name}.*.partial")):
        try:
            owner = json.loads((d / _OWNER_FILE).read_text())
            pid, host = int(owner["pid"]), owner["host"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if host != socket.gethostname() or pid_alive(pid):
            continue
        shutil.rmtree(d, ignore_errors=True)
        logging.getLogger(__name__).warning("removed '%s', the partial recording of a writer that died (pid %d "
                                            "on %s, started %s)", d, pid, host, owner.get("started", "?"))
        removed.append(d)
    return removed


# ============================================================================= reading


@dataclass
class TickData:
    """One encoder tick of a stream: the X-ray line, one frame per camera, and flags."""

    tick: int
    xray_line: np.ndarray | None
    frames: dict[str, np.ndarray | None]
    flags: list[str]


class FramesSegment:
    """Reader of a ``"frames"`` segment (full CCD frames + X-ray lines)."""

    kind = "frames"

    def __init__(self, root: Path, entry: dict[str, Any]) -> None:
        self.root = root
        self.entry = entry
        for k in ("xray", "xray_dark", "xray_bright", "ccd"):
            if k not in entry:
                raise RecordingFormatError(f"{root / 'manifest.json'}: segment '{entry.get('name')}' lacks '{k}'")
        self.name = entry["name"]
        self.first_tick, self.n_ticks, self.dropped_lines = segment_ticks(root, entry)
        if not isinstance(entry["ccd"], dict):
            raise RecordingFormatError(f"{root / 'manifest.json'}: segment '{self.name}' key 'ccd' must map camera "
                                       f"names to files, got {type(entry['ccd']).__name__}")
        self.cameras = sorted(entry["ccd"])
        self.shapes = self._ccd_shapes(root, entry)
        self.dropped = {}
        for c, v in (entry.get("dropped_frames") or {}).items():
            probe = {"name": self.name, "first_tick": self.first_tick, "n_ticks": self.n_ticks, "dropped_lines": v}
            try:
                self.dropped[c] = segment_ticks(root, probe)[2]
            except RecordingFormatError as exc:
                raise RecordingFormatError(str(exc).replace("'dropped_lines'", f"'dropped_frames' of camera {c}")
                                           ) from None
        self._stacks: dict[str, np.ndarray] = {}
        self._xray: np.ndarray | None = None

    @property
    def ticks(self) -> range:
        return range(self.first_tick, self.first_tick + self.n_ticks)

    @staticmethod
    def _ccd_shapes(root: Path, entry: dict[str, Any]) -> dict[str, tuple[int, int]]:
        """``ccd_shape`` of the manifest: camera -> (H, W), each a positive int (empty if absent)."""
        shapes = entry.get("ccd_shape") or {}
        out = {}
        for c, hw in (shapes.items() if isinstance(shapes, dict) else [("?", shapes)]):
            if (not isinstance(hw, (list, tuple)) or len(hw) != 2
                    or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in hw)):
                raise RecordingFormatError(f"{root / 'manifest.json'}: segment '{entry.get('name')}' has ccd_shape "
                                           f"{hw!r} for camera {c}; it must be [rows, columns], positive integers")
            out[c] = (hw[0], hw[1])
        return out

    def _file(self, key: str, cam: str | None = None) -> Path:
        rel = self.entry["ccd"][cam] if cam is not None else self.entry[key]
        what = f"segment '{self.name}' camera {cam}" if cam is not None else f"segment '{self.name}' key '{key}'"
        return manifest_file(self.root, rel, what)

    def _read(self, path: Path, *, memmap: bool = False) -> np.ndarray:
        """Read a TIFF of the segment; a truncated or corrupt file raises :class:`RecordingFormatError` naming it."""
        return read_tiff(self.root, path, memmap=memmap)

    def xray_lines(self) -> np.ndarray:
        """All X-ray lines, uint16 (n_ticks, n_pixels); dropped lines are zero (see :attr:`dropped_lines`)."""
        if self._xray is None:
            arr = self._read(self._file("xray"))
            if arr.ndim != 2 or arr.shape[0] != self.n_ticks:
                raise RecordingFormatError(f"recording '{self.root}': '{self.entry['xray']}' must be "
                                           f"(n_ticks={self.n_ticks}, n_pixels), got {arr.shape}")
            if arr.dtype != np.uint16:
                raise RecordingFormatError(f"recording '{self.root}': '{self.entry['xray']}' holds {arr.dtype} "
                                           "lines; X-ray lines of a recording are uint16")
            self._xray = arr
        return self._xray

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:
        """Dark and bright reference lines, uint16 (n_pixels,) each."""
        dark = self._read(self._file("xray_dark")).reshape(-1)
        bright = self._read(self._file("xray_bright")).reshape(-1)
        if dark.shape != bright.shape:
            raise RecordingFormatError(f"recording '{self.root}': segment '{self.name}' has dark and bright "
                                       f"reference lines of different lengths {dark.shape} and {bright.shape}")
        return dark, bright

    def _stack(self, cam: str) -> np.ndarray:
        if cam not in self.entry["ccd"]:
            raise MissingFrameError(cam, -1, f"no such camera in segment '{self.name}' (has {self.cameras})")
        if cam not in self._stacks:
            arr = self._read(self._file("ccd", cam), memmap=True)
            if arr.ndim == 2:
                arr = arr[None]
            rel = self.entry["ccd"][cam]
            if arr.ndim != 3 or arr.shape[0] != self.n_ticks:
                raise RecordingFormatError(f"recording '{self.root}': '{rel}' holds {arr.shape[0]} frames of shape "
                                           f"{arr.shape[1:]}, the manifest says {self.n_ticks} frames")
            if arr.dtype != np.uint8:
                raise RecordingFormatError(f"recording '{self.root}': '{rel}' holds {arr.dtype} frames; CCD frames "
                                           "of a recording are uint8 (8-bit grey): convert the stack (e.g. "
                                           "uint16 >> 8) and re-record")
            want = self.shapes.get(cam)
            if want is not None and tuple(arr.shape[1:]) != want:
                raise RecordingFormatError(f"recording '{self.root}': '{rel}' holds frames of {arr.shape[1]} x "
                                           f"{arr.shape[2]} pixels (rows x columns) but the manifest's ccd_shape "
                                           f"of camera {cam} is {want[0]} x {want[1]}: the frames are not from "
                                           "this camera or were resampled; a calibration from them would be wrong")
            self._stacks[cam] = arr
        return self._stacks[cam]

    def ccd_frame(self, camera: str, tick: int) -> np.ndarray:
        """Frame of ``camera`` at encoder ``tick`` (uint8 (H, W)); :class:`MissingFrameError` if absent."""
        if tick not in self.ticks:
            raise MissingFrameError(camera, tick, f"outside segment '{self.name}' (ticks {self.ticks.start}.."
                                                  f"{self.ticks.stop - 1})")
        if tick in self.dropped.get(camera, ()):
            raise MissingFrameError(camera, tick, "frame was dropped during acquisition")
        return np.asarray(self._stack(camera)[tick - self.first_tick])

    def __iter__(self) -> Iterator[TickData]:
        lines = self.xray_lines()
        for t in self.ticks:
            flags, frames = [], {}
            for c in self.cameras:
                try:
                    frames[c] = self.ccd_frame(c, t)
                except MissingFrameError:
                    frames[c] = None
                    flags.append(f"dropped_frame:{c}")
            line = None if t in self.dropped_lines else lines[t - self.first_tick]
            if line is None:
                flags.append("dropped_line")
            yield TickData(t, line, frames, flags)


_SEGMENT_KINDS: dict[str, Callable[[Path, dict[str, Any]], Any]] = {"frames": FramesSegment}


def register_segment_kind(kind: str, reader: Callable[[Path, dict[str, Any]], Any]) -> None:
    """Register a reader ``reader(root, manifest_entry)`` for segments of ``kind``."""
    _SEGMENT_KINDS[kind] = reader


class Recording:
    """Open a recording folder and validate its manifest.

    Parameters
    ----------
    path : path-like
        The recording folder.

    Attributes
    ----------
    manifest : dict
    rig : dict
        The public rig description.
    calibration_model : dict or None
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        mpath = self.path / "manifest.json"
        if not self.path.is_dir():
            raise FileNotFoundError(f"recording '{self.path}' does not exist or is not a folder")
        if not mpath.exists():
            raise RecordingFormatError(f"'{self.path}' is not a recording: it has no manifest.json")
        try:
            m = json.loads(mpath.read_text())
        except json.JSONDecodeError as exc:
            raise RecordingFormatError(f"'{mpath}' is not valid JSON: {exc}") from None
        if m.get("format") != RECORDING_FORMAT:
            raise RecordingFormatError(f"'{mpath}': format must be '{RECORDING_FORMAT}', got {m.get('format')!r}")
        v = m.get("format_version")
        if v != RECORDING_VERSION or isinstance(v, bool):
            hint = (f"; it is the string {v!r}: write the number {RECORDING_VERSION} without quotes"
                    if isinstance(v, str) and v.strip() == str(RECORDING_VERSION) else "")
            raise RecordingFormatError(f"'{mpath}': format_version {v!r} is not supported (this reader reads "
                                       f"the integer {RECORDING_VERSION}){hint}")
        for k in ("rig", "segments"):
            if k not in m:
                raise RecordingFormatError(f"'{mpath}' lacks '{k}'")
        if not isinstance(m["rig"], dict):
            raise RecordingFormatError(f"'{mpath}': 'rig' must be an object (the public rig description), "
                                       f"got {type(m['rig']).__name__}")
        if not isinstance(m["segments"], list) or not all(isinstance(g, dict) and "name" in g for g in m["segments"]):
            raise RecordingFormatError(f"'{mpath}': 'segments' must be a list of objects with a 'name'")
        for k in ("pitch_mm", "pixel_mm"):
            if k in m["rig"]:
                x = m["rig"][k]
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x <= 0:
                    raise RecordingFormatError(f"'{mpath}': rig '{k}' = {x!r}; it must be a finite number > 0 "
                                               f"(mm per {'encoder tick' if k == 'pitch_mm' else 'pixel'})")
        ccds = m["rig"].get("ccds") if isinstance(m["rig"].get("ccds"), dict) else {}
        for g in m["segments"]:
            for c, hw in (g.get("ccd_shape") or {}).items() if isinstance(g.get("ccd_shape"), dict) else ():
                spec = ccds.get(c) if isinstance(ccds.get(c), dict) else {}
                if (isinstance(hw, (list, tuple)) and {"height", "width"} <= set(spec)
                        and list(hw) != [spec["height"], spec["width"]]):
                    raise RecordingFormatError(
                        f"'{mpath}': segment '{g['name']}' has ccd_shape {list(hw)} for camera {c} but the rig "
                        f"description says its sensor is {spec['height']} x {spec['width']} (rows x columns): "
                        "the frames are not from this camera or were resampled")
        self.manifest = m
        self.rig = m["rig"]
        self.calibration_model = m.get("calibration_model")

    @property
    def segment_names(self) -> list[str]:
        return [s["name"] for s in self.manifest["segments"]]

    def segment(self, name: str = "calibration"):
        """The reader of segment ``name`` (its kind's registered reader)."""
        for s in self.manifest["segments"]:
            if s["name"] == name:
                kind = s.get("kind")
                if kind not in _SEGMENT_KINDS:
                    raise RecordingFormatError(f"segment '{name}' has kind {kind!r} with no registered reader "
                                               f"(known: {sorted(_SEGMENT_KINDS)}); import the module that "
                                               "registers it")
                return _SEGMENT_KINDS[kind](self.path, s)
        raise KeyError(f"recording '{self.path}' has no segment '{name}' (has {self.segment_names})")
