"""Sources of product passes for the inspector: a recorded fillet pass on disk, or any live iterator.

A *block* is a dict with

``k0``, ``k1``
    tick range [k0, k1),
``xray``
    uint16 (k1 - k0, n_pixels) raw detector lines (a row of zeros, or None
    for the whole block, marks a dropped line),
``profiles``
    {camera: (row, amp)}: the smart camera's stripe profile per column, row
    float (k1 - k0, cols) in CCD pixels (NaN: no stripe), amp its peak grey
    level; or
``windows``
    {camera: (window uint8 (k1 - k0, cols, W), row0 int (k1 - k0, cols))}:
    raw column windows, for the pipeline's own sub-pixel estimator.

The source also has ``references()`` -> (dark, bright) uint16 (n_pixels,).
Recording layout: ``docs/recording.md``, section "Fillet pass".
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

__all__ = ["FilletPassRecording", "IterSource", "decode_rows", "ROW_SCALE", "ROW_MISSING"]

ROW_SCALE = 64
ROW_MISSING = 65535


def decode_rows(code: np.ndarray, scale: int = ROW_SCALE, missing: int = ROW_MISSING) -> np.ndarray:
    """uint16 fixed-point stripe rows -> float CCD rows (NaN where ``missing``)."""
    c = np.asarray(code)
    out = c.astype(np.float64) / scale
    out[c == missing] = np.nan
    return out


class FilletPassRecording:
    """A fillet pass recorded by ``rig simulate --fillets K`` (or a real line writing the same files).

    Parameters
    ----------
    path : path-like
        The recording folder (holding ``fillets/``) or the ``fillets`` folder itself.
    block : int
        Ticks per block yielded.

    Reading is memory-mapped: memory stays constant whatever the pass length.
    """

    def __init__(self, path, block: int = 256) -> None:
        p = Path(path)
        if (p / "fillets" / "manifest.json").exists():
            p = p / "fillets"
        man = p / "manifest.json"
        if not man.exists():
            raise FileNotFoundError(f"no fillet pass in '{path}': expected '{p}/manifest.json' "
                                    "(record one with 'foodvision rig simulate --fillets K')")
        try:
            self.manifest = json.loads(man.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"fillet-pass manifest '{man}' is not valid JSON: {exc}") from None
        if self.manifest.get("format") != "foodvision-fillet-pass":
            raise ValueError(f"'{man}' is not a fillet-pass manifest (format {self.manifest.get('format')!r})")
        if int(block) < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        self.folder = p
        self.block = int(block)
        self.n_ticks = int(self.manifest["n_ticks"])
        self.n_pixels = int(self.manifest["n_pixels"])
        self.pitch_mm = float(self.manifest["pitch_mm"])
        self.cameras = list(self.manifest["cameras"])

    def references(self) -> tuple[np.ndarray, np.ndarray]:
        f = self.manifest["files"]
        return np.load(self.folder / f["dark"]), np.load(self.folder / f["bright"])

    def _open(self):
        import tifffile

        f = self.manifest["files"]
        try:
            xr = tifffile.memmap(self.folder / f["xray"], mode="r")
        except (ValueError, OSError):
            xr = tifffile.imread(self.folder / f["xray"])
        prof = {n: (np.load(self.folder / d["row"], mmap_mode="r"), np.load(self.folder / d["amp"], mmap_mode="r"))
                for n, d in f["profiles"].items()}
        return xr, prof

    def __iter__(self) -> Iterator[dict]:
        xr, prof = self._open()
        if xr.shape != (self.n_ticks, self.n_pixels):
            raise ValueError(f"X-ray lines have shape {xr.shape}, the manifest says ({self.n_ticks}, {self.n_pixels})")
        scale = int(self.manifest.get("row_scale", ROW_SCALE))
        missing = int(self.manifest.get("row_missing", ROW_MISSING))
        for k0 in range(0, self.n_ticks, self.block):
            k1 = min(self.n_ticks, k0 + self.block)
            yield {"k0": k0, "k1": k1, "xray": np.array(xr[k0:k1]),
                   "profiles": {n: (decode_rows(r[k0:k1], scale, missing), np.array(a[k0:k1]))
                                for n, (r, a) in prof.items()}}

    def __len__(self) -> int:
        return self.n_ticks


class IterSource:
    """Wrap an iterator of blocks (e.g. the live simulator) with its references.

    ``blocks`` may start with a references item ``{"k0": 0, "k1": 0, "dark":
    ..., "bright": ...}`` (as :func:`foodvision.sim.poultry.iter_fillet_pass`
    yields), or pass ``dark`` and ``bright`` explicitly.
    """

    def __init__(self, blocks, n_ticks: int, dark=None, bright=None, pitch_mm: float = 0.4) -> None:
        self._it = iter(blocks)
        self.n_ticks = int(n_ticks)
        self.pitch_mm = float(pitch_mm)
        self._first = None
        if dark is None or bright is None:
            first = next(self._it)
            if first.get("k1") != 0 or "dark" not in first:
                raise ValueError("the first block of a live source must carry 'dark' and 'bright' references "
                                 "(or pass dark= and bright=)")
            dark, bright = first["dark"], first["bright"]
        self._refs = (np.asarray(dark), np.asarray(bright))

    def references(self) -> tuple[np.ndarray, np.ndarray]:
        return self._refs

    def __iter__(self) -> Iterator[dict]:
        yield from self._it

    def __len__(self) -> int:
        return self.n_ticks
