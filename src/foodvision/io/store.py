"""Shift recordings: appendable, chunked, compressed stores of a line's data (Zarr v3).

Two formats: the walnut line's grey lines (:class:`ShiftStoreWriter` / :class:`ShiftStore`,
below) and the poultry rig's ticks, X-ray lines plus stripe profiles
(:class:`RigStoreWriter` / :class:`RigStore`); :func:`open_store` opens either.

A real line knows neither how long it will run nor that it will stop cleanly.  A shift
store is written one chunk of lines at a time and is readable while it is written:

``STORE/lines``
    Zarr v3 array ``(n_lines, width)`` of the camera's grey lines (uint8 or uint16),
    chunks of ``chunk_lines`` full lines, zstd-compressed;
``STORE/ticks``
    Zarr v3 array ``(n_lines,)`` int64: the encoder count of every line (a frame gap
    is a jump);
``STORE/committed.json``
    ``{"lines": N, "complete": bool, ...}``, replaced atomically after each chunk is
    on disk: readers trust the first ``N`` lines only.  ``complete`` becomes true when
    the writer closes.

A writer killed with SIGKILL, or stopped by a full disk, loses at most the chunk it was
writing: the arrays' metadata may announce lines beyond ``committed.json``, which readers
ignore.  The arrays are plain Zarr, so ``zarr.open_array(STORE / "lines")`` or
``dask.array.from_zarr(STORE / "lines")`` read them; napari opens them with its zarr reader.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from foodvision.io.atomic import atomic_write_json

__all__ = ["RIG_STORE_FORMAT", "STORE_FORMAT", "RigStore", "RigStoreWriter", "ShiftStoreWriter", "ShiftStore",
           "StoreError", "is_store", "open_store", "write_rig_store"]

STORE_FORMAT = "foodvision-shift-store/1"


class StoreError(ValueError):
    """A shift store that cannot be read or written as asked."""


def _zarr():
    try:
        import zarr
    except ImportError as exc:  # pragma: no cover - zarr is a dependency of the camera extra
        raise StoreError("shift stores need zarr: pip install 'foodvision[camera]'") from exc
    return zarr


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise StoreError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


class _ChunkedWriter:
    """What both store writers share: a new folder, arrays appended along their first axis one
    chunk at a time, and ``committed.json`` replaced after each chunk is on disk.

    A subclass creates its arrays in ``self._arrays`` (all with the same first-axis chunk
    ``self.chunk``), passes every append's rows to :meth:`_append`, and describes itself in
    :meth:`_committed`.
    """

    chunk: int
    _arrays: dict[str, Any]

    @staticmethod
    def _new_folder(path: str | os.PathLike) -> Path:
        path = Path(path)
        if path.exists():
            raise FileExistsError(f"store '{path}' exists: choose another --out (a store is never overwritten)")
        if not path.parent.is_dir():
            raise FileNotFoundError(f"folder '{path.parent}' for store '{path.name}' does not exist")
        return path

    def _start(self) -> None:
        self._buf: dict[str, list[np.ndarray]] = {k: [] for k in self._arrays}
        self._buffered = 0
        self.lines = 0
        self.started = time.time()
        self._commit(complete=False)

    def _committed(self) -> dict[str, Any]:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _commit(self, complete: bool) -> None:
        atomic_write_json(self.path / "committed.json",
                          {**self._committed(), "lines": self.lines, "complete": complete, "started": self.started,
                           "updated": time.time()}, overwrite=True)

    def _append(self, rows: dict[str, np.ndarray], n: int) -> None:
        for k, v in rows.items():
            self._buf[k].append(v)
        self._buffered += n
        while self._buffered >= self.chunk:
            self._write(self.chunk)

    def _write(self, n: int) -> None:
        n0 = self.lines
        for k, arr in self._arrays.items():
            parts = self._buf[k]
            data = np.concatenate(parts) if len(parts) > 1 else parts[0]
            arr.resize((n0 + n, *arr.shape[1:]))
            arr[n0:n0 + n] = data[:n]
            self._buf[k] = [data[n:]] if len(data) > n else []
        self._buffered -= n
        self.lines = n0 + n
        self._commit(complete=False)        # the chunk is on disk: readers may use it

    def close(self) -> None:
        """Write the last (partial) chunk and mark the store complete."""
        if self._buffered:
            self._write(self._buffered)
        self._commit(complete=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        if exc_type is None:
            self.close()


class ShiftStoreWriter(_ChunkedWriter):
    """Append line-scan lines to a new shift store, one durable chunk at a time.

    Parameters
    ----------
    path : path-like
        New store folder (must not exist; its parent must).
    width : int
        Pixels per line.
    dtype : {"uint8", "uint16"}
    chunk_lines : int
        Lines per chunk (the most a crash can lose).
    meta : dict, optional
        JSON-able description stored with the data (line, camera, line rate, seed...).
    """

    def __init__(self, path: str | os.PathLike, width: int, *, dtype: str = "uint8", chunk_lines: int = 512,
                 meta: dict[str, Any] | None = None) -> None:
        zarr = _zarr()
        self.path = self._new_folder(path)
        self.width = _positive_int(width, "width")
        if dtype not in ("uint8", "uint16"):
            raise StoreError(f"dtype must be 'uint8' or 'uint16', got {dtype!r}")
        self.dtype, self.chunk = np.dtype(dtype), _positive_int(chunk_lines, "chunk_lines")
        self.chunk_lines = self.chunk
        self.meta = dict(meta or {})
        g = zarr.open_group(str(self.path), mode="w-")
        self._arrays = {"lines": g.create_array("lines", shape=(0, self.width), chunks=(self.chunk, self.width),
                                                dtype=self.dtype),
                        "ticks": g.create_array("ticks", shape=(0,), chunks=(self.chunk,), dtype="int64")}
        self._start()

    def _committed(self) -> dict[str, Any]:
        return {"format": STORE_FORMAT, "width": self.width, "dtype": self.dtype.name, "chunk_lines": self.chunk,
                "meta": self.meta}

    def append(self, lines: np.ndarray, ticks: np.ndarray) -> None:
        """Append ``lines`` (n, width) with their encoder counts ``ticks`` (n,)."""
        lines = np.asarray(lines)
        ticks = np.asarray(ticks, dtype=np.int64)
        if lines.ndim != 2 or lines.shape[1] != self.width:
            raise StoreError(f"lines must have shape (n, {self.width}), got {lines.shape}")
        if lines.dtype != self.dtype:
            raise StoreError(f"lines must be {self.dtype.name}, got {lines.dtype}")
        if ticks.shape != (lines.shape[0],):
            raise StoreError(f"ticks must have shape ({lines.shape[0]},), got {ticks.shape}")
        self._append({"lines": lines, "ticks": ticks}, lines.shape[0])


class _CommittedStore:
    """What both store readers share: ``committed.json`` of the expected format, the arrays
    opened read-only, and the committed count as the length readers trust."""

    format: str

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.info = _read_committed(self.path)
        if self.info.get("format") != self.format:
            raise StoreError(f"'{self.path}': format {self.info.get('format')!r}, expected {self.format!r}")
        zarr = _zarr()
        self.arrays = {k: zarr.open_array(str(self.path / k), mode="r") for k in self._array_names()}

    def _array_names(self) -> list[str]:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    @property
    def lines(self) -> int:
        """Lines (ticks) safely stored: the committed count, never more than every array holds."""
        return int(min([self.info["lines"]] + [a.shape[0] for a in self.arrays.values()]))

    @property
    def complete(self) -> bool:
        return bool(self.info.get("complete"))

    @property
    def meta(self) -> dict[str, Any]:
        return dict(self.info.get("meta") or {})


class ShiftStore(_CommittedStore):
    """Read a shift store, complete or not (also while it is being written).

    Parameters
    ----------
    path : path-like
    """

    format = STORE_FORMAT

    def _array_names(self) -> list[str]:
        return ["lines", "ticks"]

    def describe(self) -> dict[str, Any]:
        """``lines``, ``complete``, ``format`` and the store's description."""
        return {"lines": self.lines, "complete": self.complete, "format": f"{STORE_FORMAT} (zarr v3)",
                "width": self.info["width"], "dtype": self.info["dtype"], "chunk_lines": self.info["chunk_lines"],
                "chunks": -(-self.lines // self.info["chunk_lines"]), "meta": self.meta, "path": str(self.path)}

    def read(self, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Lines ``[start, stop)`` and their encoder counts (within the committed lines)."""
        stop = self.lines if stop is None else min(int(stop), self.lines)
        return np.asarray(self.arrays["lines"][start:stop]), np.asarray(self.arrays["ticks"][start:stop])

    def blocks(self, block_lines: int, *, line_rate_hz: float | None = None) -> Iterator[Any]:
        """The stored lines as the sorter's line blocks (a tick jump inside a block splits it).

        ``t_end_s`` is the encoder count over ``line_rate_hz`` (the store's ``line_rate_hz``
        by default): a replay is timed by the belt, not by the disk.
        """
        from foodvision.sorter.stream import LineBlock

        rate = float(line_rate_hz or self.meta.get("line_rate_hz") or 0)
        if not rate > 0:
            raise StoreError("line_rate_hz: the store does not record the line rate; pass it")
        index = 0
        for lo in range(0, self.lines, int(block_lines)):
            img, tk = self.read(lo, lo + int(block_lines))
            cuts = np.flatnonzero(np.diff(tk) != 1) + 1
            for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(tk)]):
                yield LineBlock(int(tk[a]), img[a:b], float(tk[b - 1] / rate), index)
                index += 1


# ============================================================================ the poultry rig's store
RIG_STORE_FORMAT = "foodvision-rig-store/1"


class RigStoreWriter(_ChunkedWriter):
    """Append the poultry rig's ticks (X-ray lines and the CCDs' stripe profiles) to a new store.

    Layout (Zarr v3, every array chunked along the ticks, zstd-compressed)::

        STORE/xray                   uint16 (n_ticks, n_pixels): one raw X-ray line per tick
                                     (a row of zeros: a dropped line)
        STORE/profile_<CAM>_row      uint16 (n_ticks, cols): the stripe row in 1/64 pixel
                                     (65535: no stripe), as a recording's "profiles" segment
        STORE/profile_<CAM>_amp      uint8 (n_ticks, cols): the stripe's peak grey level
        STORE/ticks                  int64 (n_ticks,): the encoder count of every tick
        STORE/committed.json         {"format", "lines", "complete", "xray_dark", "xray_bright",
                                      "rig", "cameras", "meta", ...}, replaced atomically after
                                      each chunk is on disk

    As for :class:`ShiftStoreWriter`, readers trust the committed ticks only, so a store is
    readable while it is written and a writer killed with SIGKILL loses at most the chunk it
    was writing.

    Parameters
    ----------
    path : path-like
        New store folder (must not exist; its parent must).
    n_pixels : int
        X-ray detector pixels.
    cameras : dict of str to int
        ``{camera: columns}`` of the stripe profiles.
    dark, bright : array_like of uint16, shape (n_pixels,)
        The X-ray references (dark line, flat-field line) the line acquired before the run.
    rig : dict, optional
        The public rig description (``pitch_mm``, ``ccds``, ``xray``), as a recording's manifest.
    chunk_ticks : int
        Ticks per chunk (the most a crash can lose).
    meta : dict, optional
        JSON-able description (line, source, seed...).
    """

    def __init__(self, path: str | os.PathLike, n_pixels: int, cameras: dict[str, int], *, dark: Any, bright: Any,
                 rig: dict[str, Any] | None = None, chunk_ticks: int = 512,
                 meta: dict[str, Any] | None = None) -> None:
        zarr = _zarr()
        self.path = self._new_folder(path)
        self.n_pixels = _positive_int(n_pixels, "n_pixels")
        if not isinstance(cameras, dict) or not cameras:
            raise StoreError(f"cameras must be a non-empty dict {{camera: columns}}, got {cameras!r}")
        self.chunk = _positive_int(chunk_ticks, "chunk_ticks")
        self.cameras = {str(c): int(w) for c, w in cameras.items()}
        refs = []
        for name, ref in (("dark", dark), ("bright", bright)):
            r = np.asarray(ref).reshape(-1)
            if r.shape != (self.n_pixels,):
                raise StoreError(f"{name} must have shape ({self.n_pixels},), got {np.shape(ref)}")
            refs.append([int(v) for v in r])
        self._refs = refs
        self.rig = dict(rig or {})
        self.meta = dict(meta or {})
        g = zarr.open_group(str(self.path), mode="w-")
        self._arrays: dict[str, Any] = {"xray": g.create_array("xray", shape=(0, self.n_pixels),
                                                               chunks=(self.chunk, self.n_pixels), dtype="uint16")}
        for c, w in self.cameras.items():
            self._arrays[f"profile_{c}_row"] = g.create_array(f"profile_{c}_row", shape=(0, w), chunks=(self.chunk, w),
                                                              dtype="uint16")
            self._arrays[f"profile_{c}_amp"] = g.create_array(f"profile_{c}_amp", shape=(0, w), chunks=(self.chunk, w),
                                                              dtype="uint8")
        self._arrays["ticks"] = g.create_array("ticks", shape=(0,), chunks=(self.chunk,), dtype="int64")
        self._start()

    def _committed(self) -> dict[str, Any]:
        return {"format": RIG_STORE_FORMAT, "n_pixels": self.n_pixels, "cameras": self.cameras,
                "chunk_lines": self.chunk, "xray_dark": self._refs[0], "xray_bright": self._refs[1], "rig": self.rig,
                "meta": self.meta}

    def append(self, xray: np.ndarray, profiles: dict[str, tuple[np.ndarray, np.ndarray]], ticks: np.ndarray) -> None:
        """Append ``n`` ticks: X-ray lines (n, n_pixels) uint16, ``{camera: (row code uint16, amp uint8)}``
        of shape (n, cols) each, and their encoder counts (n,)."""
        xray = np.asarray(xray)
        ticks = np.asarray(ticks, dtype=np.int64)
        n = ticks.shape[0] if ticks.ndim == 1 else -1
        if xray.shape != (n, self.n_pixels) or xray.dtype != np.uint16:
            raise StoreError(f"xray must be uint16 of shape ({n}, {self.n_pixels}) for {n} ticks, got "
                             f"{xray.dtype} {xray.shape}")
        if set(profiles) != set(self.cameras):
            raise StoreError(f"profiles must have the cameras {sorted(self.cameras)}, got {sorted(profiles)}")
        rows = {"xray": xray, "ticks": ticks}
        for c, (row, amp) in profiles.items():
            row, amp = np.asarray(row), np.asarray(amp)
            w = self.cameras[c]
            if row.shape != (n, w) or row.dtype != np.uint16 or amp.shape != (n, w) or amp.dtype != np.uint8:
                raise StoreError(f"profiles[{c!r}] must be (uint16 row code, uint8 amp) of shape ({n}, {w}), got "
                                 f"{row.dtype} {row.shape}, {amp.dtype} {amp.shape}")
            rows[f"profile_{c}_row"], rows[f"profile_{c}_amp"] = row, amp
        self._append(rows, n)


class RigStore(_CommittedStore):
    """Read a poultry rig store, complete or not (also while it is being written).

    Parameters
    ----------
    path : path-like
    """

    format = RIG_STORE_FORMAT

    @property
    def cameras(self) -> dict[str, int]:
        """``{camera: columns}`` of the stripe profiles."""
        return dict(self.info["cameras"])

    def _array_names(self) -> list[str]:
        return ["xray", "ticks"] + [f"profile_{c}_{k}" for c in self.cameras for k in ("row", "amp")]

    @property
    def rig(self) -> dict[str, Any]:
        return dict(self.info.get("rig") or {})

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:
        """The dark and bright X-ray reference lines, uint16 (n_pixels,)."""
        return (np.asarray(self.info["xray_dark"], np.uint16), np.asarray(self.info["xray_bright"], np.uint16))

    def describe(self) -> dict[str, Any]:
        """``lines`` (ticks), ``complete``, ``format`` and the store's description."""
        return {"lines": self.lines, "complete": self.complete, "format": f"{RIG_STORE_FORMAT} (zarr v3)",
                "line": "poultry", "n_pixels": self.info["n_pixels"], "cameras": self.cameras,
                "chunk_lines": self.info["chunk_lines"], "chunks": -(-self.lines // self.info["chunk_lines"]),
                "meta": self.meta, "path": str(self.path)}


def write_rig_store(segment: Any, out: str | os.PathLike, *, chunk_ticks: int = 512, block: int = 256,
                    meta: dict[str, Any] | None = None) -> RigStoreWriter:
    """Append a fillet pass (a recording's ``"profiles"`` segment, or any reader with its members) to a new
    rig store, ``block`` ticks at a time, and close the store.

    Parameters
    ----------
    segment : ProfileSegment-like
        ``n_ticks``, ``n_pixels``, ``first_tick``, ``name``, ``rig``, ``xray_lines()``,
        ``profiles()`` (row codes uint16, amps uint8), ``xray_references()``.
    out : path-like
        New store folder.
    chunk_ticks, block : int
        Ticks per stored chunk; ticks appended at a time.
    meta : dict, optional
        Stored with the data; the segment's name and first tick are added.
    """
    if isinstance(block, bool) or int(block) != block or block < 1:
        raise StoreError(f"block must be a positive integer, got {block!r}")
    dark, bright = segment.xray_references()
    xr, prof = segment.xray_lines(), segment.profiles()
    first = int(getattr(segment, "first_tick", 0))
    meta = {**(meta or {}), "segment": getattr(segment, "name", None), "first_tick": first}
    w = RigStoreWriter(out, int(segment.n_pixels), {c: int(r.shape[1]) for c, (r, _) in prof.items()}, dark=dark,
                       bright=bright, rig=getattr(segment, "rig", None), chunk_ticks=chunk_ticks, meta=meta)
    for k0 in range(0, int(segment.n_ticks), int(block)):
        k1 = min(int(segment.n_ticks), k0 + int(block))
        w.append(np.asarray(xr[k0:k1]), {c: (np.asarray(r[k0:k1]), np.asarray(a[k0:k1])) for c, (r, a) in prof.items()},
                 np.arange(first + k0, first + k1))
    w.close()
    return w


def _read_committed(path: Path) -> dict[str, Any]:
    c = path / "committed.json"
    if not c.is_file():
        raise StoreError(f"'{path}' is not a shift store (no committed.json); record one with 'foodvision record'")
    try:
        return json.loads(c.read_text())
    except (OSError, ValueError) as exc:
        raise StoreError(f"'{c}' is not readable JSON: {exc}") from None


def open_store(path: str | os.PathLike) -> ShiftStore | RigStore:
    """A shift store of either line (walnut: :class:`ShiftStore`, poultry rig: :class:`RigStore`)."""
    info = _read_committed(Path(path))
    return RigStore(path) if info.get("format") == RIG_STORE_FORMAT else ShiftStore(path)


def is_store(path: str | os.PathLike) -> bool:
    """True if ``path`` is a shift store folder (it has ``committed.json``)."""
    return (Path(path) / "committed.json").is_file()
