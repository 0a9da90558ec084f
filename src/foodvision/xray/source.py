"""Product-pass sources for the inspector: a recorded ``"profiles"`` segment, or any live stream.

What the inspector consumes is a stream of *blocks* of consecutive ticks,
:class:`~foodvision.xray.block.TickBlock` (X-ray lines plus stripe profiles,
raw column windows or full frames; see its attributes for shapes and units).

:class:`ProfileSegment` reads the production storage (``docs/recording.md``,
"Fillet pass") and also implements the project's
:class:`foodvision.io.sources.Source` protocol (``ticks``, ``cameras``,
``xray_lines()``, ``xray_references()``, ``ccd_frame()`` -- which raises
:class:`~foodvision.io.recording.MissingFrameError`, since a production line
keeps profiles, not frames -- and ``__iter__`` of ``TickData``), so generic
tools can read it; :func:`blocks_from_ticks` turns any ``TickData`` source
(e.g. the live twin with full frames) into blocks.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

# ROW_SCALE, ROW_MISSING, decode_rows: the stripe-row codec of "profiles" segments is the recording format's
from foodvision.io.recording import (
    ROW_MISSING,
    ROW_SCALE,
    MissingFrameError,
    Recording,
    RecordingFormatError,
    TickData,
    decode_rows,
    manifest_file,
    read_tiff,
    register_segment_kind,
    segment_ticks,
)
from foodvision.xray.block import TickBlock, as_tick_block

__all__ = ["ProfileSegment", "StoreSegment", "IterSource", "open_fillet_pass", "blocks_from_ticks", "decode_rows",
           "ROW_SCALE",
           "ROW_MISSING"]


class ProfileSegment:
    """Reader of a ``"profiles"`` segment: X-ray lines plus per-camera stripe profiles, memory-mapped.

    Parameters
    ----------
    root : Path
        Recording folder.
    entry : dict
        The segment's manifest entry.
    """

    kind = "profiles"

    def __init__(self, root: Path, entry: dict[str, Any]) -> None:
        self.root = Path(root)
        self.entry = entry
        for k in ("xray", "xray_dark", "xray_bright", "profiles", "n_pixels"):
            if k not in entry:
                raise RecordingFormatError(f"{self.root / 'manifest.json'}: profiles segment "
                                           f"'{entry.get('name')}' lacks '{k}'")
        self.name = entry["name"]
        self.first_tick, self.n_ticks, self.dropped_lines = segment_ticks(self.root, entry)
        self.n_pixels = int(entry["n_pixels"])
        self.scale = int(entry.get("row_scale", ROW_SCALE))
        self.missing = int(entry.get("row_missing", ROW_MISSING))
        self.rig: dict = {}
        self.calibration_model = None
        self._xray = None
        self._prof = None

    def _path(self, rel: str, what: str = "a file") -> Path:
        return manifest_file(self.root, rel, f"segment '{self.name}' {what}")

    # --- Source protocol -------------------------------------------------------------------
    @property
    def ticks(self) -> range:
        return range(self.first_tick, self.first_tick + self.n_ticks)

    @property
    def cameras(self) -> list[str]:
        return sorted(self.entry["profiles"])

    def xray_lines(self) -> np.ndarray:
        """uint16 (n_ticks, n_pixels), memory-mapped."""
        if self._xray is None:

            p = self._path(self.entry["xray"], "key 'xray'")
            arr = read_tiff(self.root, p, memmap=True)
            if arr.shape != (self.n_ticks, self.n_pixels):
                raise RecordingFormatError(f"'{self.entry['xray']}' has shape {arr.shape}, the manifest says "
                                           f"({self.n_ticks}, {self.n_pixels})")
            self._xray = arr
        return self._xray

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:

        return (read_tiff(self.root, self._path(self.entry["xray_dark"], "key 'xray_dark'")).reshape(-1),
                read_tiff(self.root, self._path(self.entry["xray_bright"], "key 'xray_bright'")).reshape(-1))

    def ccd_frame(self, camera: str, tick: int) -> np.ndarray:
        raise MissingFrameError(camera, tick, f"segment '{self.name}' stores stripe profiles, not frames")

    def profiles(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{camera: (row code uint16 (n_ticks, cols), amp uint8 (n_ticks, cols))}, memory-mapped."""
        if self._prof is None:
            out = {}
            for c, d in self.entry["profiles"].items():
                rp, ap = self._path(d["row"], f"camera {c} 'row'"), self._path(d["amp"], f"camera {c} 'amp'")
                try:
                    r = np.load(rp, mmap_mode="r", allow_pickle=False)
                    a = np.load(ap, mmap_mode="r", allow_pickle=False)
                except (ValueError, OSError, EOFError) as exc:
                    raise RecordingFormatError(f"recording '{self.root}': profiles of camera {c} in '{self.name}' "
                                               f"are corrupt or truncated ({type(exc).__name__}: "
                                               f"{str(exc)[:200]}); re-record or restore them") from None
                if r.shape[0] != self.n_ticks or r.shape != a.shape:
                    raise RecordingFormatError(f"profiles of camera {c} in '{self.name}' have shapes {r.shape}, "
                                               f"{a.shape}; expected ({self.n_ticks}, cols) each")
                out[c] = (r, a)
            self._prof = out
        return self._prof

    def blocks(self, block: int = 256) -> Iterator[TickBlock]:
        """Blocks of ``block`` ticks (constant memory), with the stripe profiles decoded to CCD rows."""
        if int(block) < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        xr = self.xray_lines()
        prof = self.profiles()
        for k0 in range(0, self.n_ticks, int(block)):
            k1 = min(self.n_ticks, k0 + int(block))
            yield TickBlock(k0, k1, xray=np.array(xr[k0:k1]),
                            profiles={c: (decode_rows(r[k0:k1], self.scale, self.missing), np.array(a[k0:k1]))
                                      for c, (r, a) in prof.items()})

    def __iter__(self) -> Iterator[TickData]:
        xr = self.xray_lines()
        dropped = self.dropped_lines
        for i, t in enumerate(self.ticks):
            yield TickData(t, None if t in dropped else np.asarray(xr[i]), {c: None for c in self.cameras},
                           ["profiles_only"])

    def __len__(self) -> int:
        return self.n_ticks


register_segment_kind("profiles", ProfileSegment)


class StoreSegment(ProfileSegment):
    """The fillet pass in a poultry rig store (:class:`foodvision.io.store.RigStore`, Zarr v3).

    The same members as :class:`ProfileSegment`, over the store's committed ticks only: a
    store whose writer died is read up to its last complete chunk.

    Parameters
    ----------
    store : RigStore or path-like
    """

    def __init__(self, store: Any) -> None:
        from foodvision.io.store import RigStore

        self.store = store if isinstance(store, RigStore) else RigStore(store)
        st = self.store
        n = st.lines
        entry = {"name": "store", "kind": "profiles", "first_tick": 0, "n_ticks": n,
                 "n_pixels": int(st.info["n_pixels"]), "xray": "xray", "xray_dark": "committed.json",
                 "xray_bright": "committed.json",
                 "profiles": {c: {"row": f"profile_{c}_row", "amp": f"profile_{c}_amp", "width": w}
                              for c, w in st.cameras.items()}, "dropped_lines": [], "meta": st.meta}
        super().__init__(st.path, entry)
        self.rig = st.rig

    def xray_lines(self):
        """uint16 (n_ticks, n_pixels), a Zarr array sliced on demand."""
        return self.store.arrays["xray"]

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:
        return self.store.xray_references()

    def profiles(self) -> dict[str, tuple[Any, Any]]:
        """{camera: (row code uint16 (n_ticks, cols), amp uint8 (n_ticks, cols))}, Zarr arrays."""
        a = self.store.arrays
        return {c: (a[f"profile_{c}_row"], a[f"profile_{c}_amp"]) for c in self.store.cameras}


def open_fillet_pass(recording, segment: str | None = None) -> ProfileSegment:
    """The fillet pass of a recording folder (the first ``"profiles"`` segment unless named), or of a
    poultry rig store (:class:`StoreSegment`; a store holds one pass, ``segment`` is ignored)."""
    from foodvision.io.store import is_store

    if not isinstance(recording, Recording) and is_store(recording):
        return StoreSegment(recording)
    rec = recording if isinstance(recording, Recording) else Recording(recording)
    names = [s["name"] for s in rec.manifest["segments"] if s.get("kind") == "profiles"]
    if segment is None:
        if not names:
            raise RecordingFormatError(f"recording '{rec.path}' has no fillet pass (no 'profiles' segment; has "
                                       f"{rec.segment_names}): record one with 'foodvision rig simulate --fillets K'")
        segment = names[0]
    seg = rec.segment(segment)
    if not isinstance(seg, ProfileSegment):
        raise RecordingFormatError(f"segment '{segment}' of '{rec.path}' is not a profiles segment")
    seg.rig = rec.rig
    return seg


class IterSource:
    """Wrap an iterator of blocks (e.g. :func:`foodvision.sim.poultry.iter_fillet_pass`) as a block source.

    The items are :class:`~foodvision.xray.block.TickBlock` or dicts of the same keys (converted).
    ``blocks`` may start with a references item ``{"k0": 0, "k1": 0, "dark":
    ..., "bright": ...}``, or pass ``dark`` and ``bright``.
    """

    def __init__(self, blocks, n_ticks: int, dark=None, bright=None) -> None:
        self._it = iter(blocks)
        self.n_ticks = int(n_ticks)
        if dark is None or bright is None:
            first = next(self._it)
            if first.get("k1") != 0 or "dark" not in first:
                raise ValueError("the first block of a live source must carry 'dark' and 'bright' references "
                                 "(or pass dark= and bright=)")
            dark, bright = first["dark"], first["bright"]
        self._refs = (np.asarray(dark), np.asarray(bright))

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:
        return self._refs

    def blocks(self, block: int = 256) -> Iterator[TickBlock]:
        """The wrapped blocks as they come (``block`` is ignored: the producer chose the size)."""
        for b in self._it:
            yield as_tick_block(b)

    def __len__(self) -> int:
        return self.n_ticks


def blocks_from_ticks(source, n_pixels: int, block: int = 64) -> Iterator[TickBlock]:
    """Group a ``TickData`` stream (e.g. the live twin, full CCD frames) into blocks of ``frames``.

    A block ends after ``block`` ticks or at a gap in the tick numbers; a missing or wrongly sized
    X-ray line becomes a row of zeros (a dropped line).
    """
    buf: list[TickData] = []
    first = None
    ticks = getattr(source, "ticks", None)
    t_start = ticks.start if isinstance(ticks, range) else 0

    def emit(items):
        k0 = items[0].tick - t_start
        lines = np.zeros((len(items), n_pixels), np.uint16)
        for i, td in enumerate(items):
            if td.xray_line is not None and np.shape(td.xray_line) == (n_pixels,):
                lines[i] = td.xray_line
        cams = sorted({c for td in items for c in td.frames})
        return TickBlock(k0, k0 + len(items), xray=lines,
                         frames={c: [td.frames.get(c) for td in items] for c in cams})

    for td in source:
        if first is None:
            first = td.tick
        if buf and td.tick != buf[-1].tick + 1:
            yield emit(buf)
            buf = []
        buf.append(td)
        if len(buf) >= block:
            yield emit(buf)
            buf = []
    if buf:
        yield emit(buf)
