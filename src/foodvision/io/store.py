"""Shift recordings: an appendable, chunked, compressed store of line-scan lines (Zarr v3).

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

__all__ = ["STORE_FORMAT", "ShiftStoreWriter", "ShiftStore", "StoreError"]

STORE_FORMAT = "foodvision-shift-store/1"


class StoreError(ValueError):
    """A shift store that cannot be read or written as asked."""


def _zarr():
    try:
        import zarr
    except ImportError as exc:  # pragma: no cover - zarr is a dependency of the camera extra
        raise StoreError("shift stores need zarr: pip install 'foodvision[camera]'") from exc
    return zarr


class ShiftStoreWriter:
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
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"store '{self.path}' exists: choose another --out (a store is never overwritten)")
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"folder '{self.path.parent}' for store '{self.path.name}' does not exist")
        if int(width) != width or width < 1:
            raise StoreError(f"width must be a positive integer, got {width!r}")
        if dtype not in ("uint8", "uint16"):
            raise StoreError(f"dtype must be 'uint8' or 'uint16', got {dtype!r}")
        if int(chunk_lines) != chunk_lines or chunk_lines < 1:
            raise StoreError(f"chunk_lines must be a positive integer, got {chunk_lines!r}")
        self.width, self.dtype, self.chunk_lines = int(width), np.dtype(dtype), int(chunk_lines)
        self.meta = dict(meta or {})
        g = zarr.open_group(str(self.path), mode="w-")
        self._lines = g.create_array("lines", shape=(0, self.width), chunks=(self.chunk_lines, self.width),
                                     dtype=self.dtype)
        self._ticks = g.create_array("ticks", shape=(0,), chunks=(self.chunk_lines,), dtype="int64")
        self._buf: list[np.ndarray] = []
        self._tbuf: list[np.ndarray] = []
        self._buffered = 0
        self.lines = 0
        self.started = time.time()
        self._commit(complete=False)

    def _commit(self, complete: bool) -> None:
        atomic_write_json(self.path / "committed.json",
                          {"format": STORE_FORMAT, "lines": self.lines, "complete": complete,
                           "width": self.width, "dtype": self.dtype.name, "chunk_lines": self.chunk_lines,
                           "started": self.started, "updated": time.time(), "meta": self.meta}, overwrite=True)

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
        self._buf.append(lines)
        self._tbuf.append(ticks)
        self._buffered += lines.shape[0]
        while self._buffered >= self.chunk_lines:
            self._write(self.chunk_lines)

    def _write(self, n: int) -> None:
        data = np.concatenate(self._buf) if len(self._buf) > 1 else self._buf[0]
        tk = np.concatenate(self._tbuf) if len(self._tbuf) > 1 else self._tbuf[0]
        head, rest = data[:n], data[n:]
        n0 = self.lines
        self._lines.resize((n0 + n, self.width))
        self._ticks.resize((n0 + n,))
        self._lines[n0:n0 + n] = head
        self._ticks[n0:n0 + n] = tk[:n]
        self.lines = n0 + n
        self._buf = [rest] if len(rest) else []
        self._tbuf = [tk[n:]] if len(rest) else []
        self._buffered = len(rest)
        self._commit(complete=False)        # the chunk is on disk: readers may use it

    def close(self) -> None:
        """Write the last (partial) chunk and mark the store complete."""
        if self._buffered:
            self._write(self._buffered)
        self._commit(complete=True)

    def __enter__(self) -> ShiftStoreWriter:
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        if exc_type is None:
            self.close()


class ShiftStore:
    """Read a shift store, complete or not (also while it is being written).

    Parameters
    ----------
    path : path-like
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        c = self.path / "committed.json"
        if not c.is_file():
            raise StoreError(f"'{self.path}' is not a shift store (no committed.json); record one with "
                             "'foodvision record'")
        try:
            self.info = json.loads(c.read_text())
        except (OSError, ValueError) as exc:
            raise StoreError(f"'{c}' is not readable JSON: {exc}") from None
        if self.info.get("format") != STORE_FORMAT:
            raise StoreError(f"'{self.path}': format {self.info.get('format')!r}, expected {STORE_FORMAT!r}")
        zarr = _zarr()
        self._lines = zarr.open_array(str(self.path / "lines"), mode="r")
        self._ticks = zarr.open_array(str(self.path / "ticks"), mode="r")

    @property
    def lines(self) -> int:
        """Lines safely stored (the committed count; never more than the arrays hold)."""
        return int(min(self.info["lines"], self._lines.shape[0], self._ticks.shape[0]))

    @property
    def complete(self) -> bool:
        return bool(self.info.get("complete"))

    @property
    def meta(self) -> dict[str, Any]:
        return dict(self.info.get("meta") or {})

    def describe(self) -> dict[str, Any]:
        """``lines``, ``complete``, ``format`` and the store's description."""
        return {"lines": self.lines, "complete": self.complete, "format": f"{STORE_FORMAT} (zarr v3)",
                "width": self.info["width"], "dtype": self.info["dtype"], "chunk_lines": self.info["chunk_lines"],
                "chunks": -(-self.lines // self.info["chunk_lines"]), "meta": self.meta, "path": str(self.path)}

    def read(self, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Lines ``[start, stop)`` and their encoder counts (within the committed lines)."""
        stop = self.lines if stop is None else min(int(stop), self.lines)
        return np.asarray(self._lines[start:stop]), np.asarray(self._ticks[start:stop])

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
