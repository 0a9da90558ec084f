"""Walnut fragment datasets on disk: a folder of PNG images, ``labels.csv`` and a JSON sidecar.

Folder format (version 1)
-------------------------
``labels.csv``
    UTF-8 CSV with a header row and at least the columns

    ``path``
        image path relative to the folder (forward slashes), e.g.
        ``images/0001.png``; absolute paths and paths leaving the folder are
        refused;
    ``label``
        ``meat`` or ``shell``;
    ``subtype``
        ``light_meat``, ``dark_meat``, ``shell_inner``, ``shell_outer``, or
        empty when unknown (it must agree with ``label`` when given).

    Extra columns are kept (``extra``) and ignored.
``dataset.json``
    ``{"format": "foodvision.walnut.dataset", "format_version": 1,
    "mm_per_px": 0.2, "generator": {...} or null, ...}``; ``mm_per_px`` is
    required (the texture features are not scale invariant), ``generator``
    records the generator's name, version, seed and parameters for synthetic
    sets and is null for real images.
images
    8-bit grey PNG (or any format Pillow reads); colour images are converted
    to grey with Pillow's ITU-R 601-2 luma ``L = 0.299 R + 0.587 G + 0.114 B``,
    16-bit images are refused (convert them explicitly).  One fragment per
    image on the bright backlight; the largest segmented component is used.

A user's folder of real images in this form goes through every command
(``evaluate``, ``train``).
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from foodvision import __version__
from foodvision._progress import Progress, report
from foodvision._validation import check_image_uint8
from foodvision.io.atomic import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
)
from foodvision.io.images import MAX_IMAGE_PIXELS, ImageFileError, check_image_file, pillow_limit
from foodvision.texture import extract_batch
from foodvision.walnut.labels import LABEL_OF_SUBTYPE, SUBTYPES
from foodvision.walnut.labels import LABELS as _LABELS
from foodvision.walnut.segmentation import segment_largest

__all__ = ["WalnutDataset", "load_dataset", "write_dataset", "synthesize", "read_image",
           "DATASET_FORMAT", "DATASET_FORMAT_VERSION", "LABELS_FILE", "SIDECAR_FILE", "DatasetError"]

DATASET_FORMAT = "foodvision.walnut.dataset"
DATASET_FORMAT_VERSION = 1
LABELS_FILE = "labels.csv"
SIDECAR_FILE = "dataset.json"


class DatasetError(ValueError):
    """A dataset folder that does not follow the format (the message names the file, row and column)."""


def read_image(path: str | os.PathLike, *, max_pixels: int | None = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Read an image file as a 2-D uint8 grey array (colour -> luma), with a clear error.

    Parameters
    ----------
    path : path-like
    max_pixels : int or None
        Largest image (width x height) read (:data:`foodvision.io.images.MAX_IMAGE_PIXELS` by
        default); None: no limit.

    Returns
    -------
    ndarray of uint8, shape (H, W)

    Raises
    ------
    DatasetError
        Naming the file: missing, a folder, not an image, truncated, 16-bit or float, more than
        one page (multi-page TIFF), or over ``max_pixels`` (:func:`foodvision.io.images.check_image_file`).
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        check_image_file(path, max_pixels=max_pixels)
    except ImageFileError as exc:
        raise DatasetError(str(exc)) from None
    try:
        with pillow_limit(max_pixels), Image.open(path) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I", "F"):
                raise DatasetError(f"image '{path}' is {im.mode} (16-bit or float); convert it to 8-bit grey first, "
                                   "e.g. with skimage.util.img_as_ubyte")
            if im.mode != "L":
                im = im.convert("L")
            arr = np.asarray(im, dtype=np.uint8)
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as exc:
        raise DatasetError(f"image '{path}' cannot be read: {exc}") from None
    return np.ascontiguousarray(arr)


@dataclass
class WalnutDataset:
    """Labelled fragment images, on disk (``root``) or in memory (``arrays``).

    Attributes
    ----------
    root : Path or None
        The dataset folder (None for an in-memory set).
    paths : list of str
        Image paths relative to ``root`` (in-memory: synthetic names).
    labels : list of str
        ``"meat"`` or ``"shell"``.
    subtypes : list of str
        Subtype or ``""`` when unknown.
    mm_per_px : float
    meta : dict
        The JSON sidecar.
    arrays : list of ndarray or None
        In-memory images.
    """

    root: Path | None
    paths: list[str]
    labels: list[str]
    subtypes: list[str]
    mm_per_px: float
    meta: dict[str, Any] = field(default_factory=dict)
    arrays: list[np.ndarray] | None = None
    extra: list[dict[str, str]] | None = None
    _features: np.ndarray | None = field(default=None, repr=False)
    _masks: list[np.ndarray] | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.paths)

    @property
    def y(self) -> np.ndarray:
        """Int labels, 1 = shell, 0 = meat."""
        return np.array([1 if v == "shell" else 0 for v in self.labels], dtype=np.int64)

    def image(self, i: int) -> np.ndarray:
        """Image ``i`` as uint8 (H, W)."""
        if self.arrays is not None:
            return self.arrays[i]
        assert self.root is not None
        return read_image(self.root / self.paths[i])

    def images(self) -> list[np.ndarray]:
        """All images, uint8 (H_i, W_i), in row order (read from disk each call)."""
        return [self.image(i) for i in range(len(self))]

    def masks(self, images: Sequence[np.ndarray] | None = None, *, progress: Progress | None = None
              ) -> list[np.ndarray]:
        """Segmented foreground (largest fragment) of every image; cached.

        Parameters
        ----------
        images : sequence of uint8 arrays, optional
            The images if already read (default :meth:`images`).
        progress : callable, optional
            ``progress(done, total)`` after each image (:mod:`foodvision._progress`).

        Returns
        -------
        list of bool arrays (H_i, W_i)

        Raises
        ------
        DatasetError
            An image without a fragment (named with its labels.csv line).
        """
        if self._masks is None:
            imgs = images if images is not None else self.images()
            out = []
            for i, im in enumerate(imgs):
                try:
                    out.append(segment_largest(im))
                except ValueError as exc:
                    raise DatasetError(f"{self._where(i)}: {exc}") from None
                report(progress, i + 1, len(imgs))
            self._masks = out
        else:
            report(progress, len(self._masks), len(self._masks))
        return self._masks

    def features(self, n_jobs: int = 1, *, progress: Progress | None = None) -> np.ndarray:
        """All 56 texture features of every fragment (segmented), shape (n, 56); cached.

        ``progress(done, total)`` (:mod:`foodvision._progress`) counts two
        steps per image, its segmentation and its features: ``total`` is 2 n.
        """
        if self._features is None:
            imgs = self.images()
            n = len(imgs)
            masks = self.masks(imgs, progress=None if progress is None else (lambda d, _t: progress(d, 2 * n)))
            rows = []
            chunk = 64
            for s in range(0, len(imgs), chunk):
                try:
                    rows.append(np.asarray(extract_batch(imgs[s:s + chunk], masks[s:s + chunk], n_jobs=n_jobs),
                                           dtype=np.float64))
                except ValueError as exc:
                    raise DatasetError(f"feature extraction failed in images {s}..{s + chunk - 1} of "
                                       f"{self._where(s)}: {exc}") from None
                report(progress, n + min(s + chunk, n), 2 * n)
            self._features = np.vstack(rows) if rows else np.zeros((0, 56))
        return self._features

    def _where(self, i: int) -> str:
        if self.root is None:
            return f"image {i} ({self.paths[i]})"
        return f"'{self.root / self.paths[i]}' ({LABELS_FILE} line {i + 2})"

    def counts(self) -> dict[str, int]:
        """Number of images of each subtype (or label when the subtype is unknown)."""
        out: dict[str, int] = {}
        for s, lab in zip(self.subtypes, self.labels):
            k = s or lab
            out[k] = out.get(k, 0) + 1
        return out

    @classmethod
    def from_arrays(cls, images: Sequence[np.ndarray], labels: Sequence[str], subtypes: Sequence[str] | None = None,
                    *, mm_per_px: float = 0.2, meta: dict | None = None) -> WalnutDataset:
        """An in-memory dataset (validated like a folder)."""
        images = [check_image_uint8(im, f"images[{i}]") for i, im in enumerate(images)]
        labels = [str(v) for v in labels]
        subtypes = [str(v) for v in subtypes] if subtypes is not None else [""] * len(labels)
        if not len(images) == len(labels) == len(subtypes):
            raise ValueError(f"images ({len(images)}), labels ({len(labels)}) and subtypes ({len(subtypes)}) "
                             "must have the same length")
        sub2lab = LABEL_OF_SUBTYPE
        for i, (lab, sub) in enumerate(zip(labels, subtypes)):
            _check_row_label(lab, sub, sub2lab, f"labels[{i}]")
        return cls(None, [f"<memory>/{i:04d}" for i in range(len(images))], labels, subtypes, float(mm_per_px),
                   dict(meta or {}), list(images))


def _check_row_label(label: str, subtype: str, sub2lab: dict[str, str], where: str) -> None:
    if label not in _LABELS:
        raise DatasetError(f"{where}: label must be 'meat' or 'shell', got {label!r}")
    if subtype:
        if subtype not in sub2lab:
            raise DatasetError(f"{where}: subtype must be one of {sorted(sub2lab)} or empty, got {subtype!r}")
        if sub2lab[subtype] != label:
            raise DatasetError(f"{where}: subtype {subtype!r} is a {sub2lab[subtype]}, but label says {label!r}")


def load_dataset(folder: str | os.PathLike, *, check_images: bool = True) -> WalnutDataset:
    """Load a dataset folder (see the module docstring for the format).

    Parameters
    ----------
    folder : path-like
    check_images : bool
        Check that every image exists and can be decoded (reads them all once).

    Returns
    -------
    WalnutDataset

    Raises
    ------
    DatasetError
        Missing folder, ``labels.csv`` or sidecar; a missing column; a bad row
        (its line number is given); a missing or unreadable image (named).
    """
    root = Path(folder)
    if not root.is_dir():
        raise DatasetError(f"dataset folder '{root}' does not exist or is not a folder")
    side = root / SIDECAR_FILE
    if not side.is_file():
        raise DatasetError(f"'{side}' is missing: every dataset needs a JSON sidecar with at least "
                           '{"mm_per_px": <resolution>} (0.2 for the rig of section 5.5.4)')
    try:
        meta = json.loads(side.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"'{side}' is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"'{side}' must hold a JSON object, got {type(meta).__name__}")
    if "format_version" in meta and meta["format_version"] != DATASET_FORMAT_VERSION:
        raise DatasetError(f"'{side}': format_version {meta['format_version']!r} is not supported "
                           f"(this foodvision reads {DATASET_FORMAT_VERSION})")
    try:
        mm_per_px = float(meta["mm_per_px"])
        if not (np.isfinite(mm_per_px) and mm_per_px > 0):
            raise ValueError
    except (KeyError, TypeError, ValueError):
        raise DatasetError(f"'{side}': 'mm_per_px' must be a positive number, got {meta.get('mm_per_px')!r}") \
            from None
    lab_file = root / LABELS_FILE
    if not lab_file.is_file():
        raise DatasetError(f"'{lab_file}' is missing: it must list path,label,subtype for every image")
    try:
        text = lab_file.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"'{lab_file}' is not UTF-8 text: {exc}") from None
    reader = csv.DictReader(io.StringIO(text))
    cols = reader.fieldnames or []
    missing = [c for c in ("path", "label", "subtype") if c not in cols]
    if missing:
        raise DatasetError(f"'{lab_file}': missing column(s) {missing}; the header must contain path,label,subtype "
                           f"(found {cols})")
    sub2lab = LABEL_OF_SUBTYPE
    paths, labels, subtypes, extra = [], [], [], []
    seen: dict[str, int] = {}
    root_res = root.resolve()
    for row in reader:
        line = reader.line_num
        where = f"'{lab_file}' line {line}"
        if None in row or any(row.get(c) is None for c in ("path", "label", "subtype")):
            raise DatasetError(f"{where}: wrong number of fields (expected the {len(cols)} of the header)")
        p = row["path"].strip()
        lab = row["label"].strip()
        sub = row["subtype"].strip()
        if not p:
            raise DatasetError(f"{where}: empty path")
        pp = PurePosixPath(p.replace("\\", "/"))
        if pp.is_absolute() or ".." in pp.parts:
            raise DatasetError(f"{where}: path {p!r} must be relative to the dataset folder and stay inside it")
        if str(pp) in seen:
            raise DatasetError(f"{where}: path {p!r} already listed on line {seen[str(pp)]}")
        seen[str(pp)] = line
        _check_row_label(lab, sub, sub2lab, where)
        full = root / pp
        if not full.resolve().is_relative_to(root_res):
            raise DatasetError(f"{where}: path {p!r} leaves the dataset folder")
        if check_images:
            if not full.is_file():
                raise DatasetError(f"{where}: image '{full}' does not exist")
            try:
                read_image(full)
            except DatasetError as exc:
                raise DatasetError(f"{where}: {exc}") from None
        paths.append(str(pp))
        labels.append(lab)
        subtypes.append(sub)
        extra.append({k: v for k, v in row.items() if k not in ("path", "label", "subtype")})
    if not paths:
        raise DatasetError(f"'{lab_file}' lists no images")
    return WalnutDataset(root, paths, labels, subtypes, mm_per_px, meta, None, extra)


def synthesize(seed: int, config: Any = None, *, progress: Progress | None = None) -> WalnutDataset:
    """An in-memory synthetic dataset from :mod:`foodvision.sim.walnut`.

    Parameters
    ----------
    seed : int
    config : foodvision.sim.walnut.GeneratorConfig, optional
        Default: table 5.1's composition (851 fragments), 0.2 mm/px.
    progress : callable, optional
        ``progress(done, total)`` after each fragment (:mod:`foodvision._progress`).

    Returns
    -------
    WalnutDataset
    """
    from foodvision.sim.walnut import (
        GENERATOR_VERSION,
        GeneratorConfig,
        generate_fragments,
    )

    config = config or GeneratorConfig()
    total = _n_fragments(config)
    imgs, labels, subs = [], [], []
    sub2lab = LABEL_OF_SUBTYPE
    for _, sub, img, _mask, _info in generate_fragments(seed, config):
        imgs.append(img)
        labels.append(sub2lab[sub])
        subs.append(sub)
        report(progress, len(imgs), total)
    meta = _sidecar(seed, config, GENERATOR_VERSION)
    return WalnutDataset.from_arrays(imgs, labels, subs, mm_per_px=config.mm_per_px, meta=meta)


def _n_fragments(config: Any) -> int | None:
    """Fragments the generator will draw for ``config`` (None if its counts are not known up front)."""
    try:
        return int(sum(int(config.counts.get(s, 0)) for s in SUBTYPES))
    except (AttributeError, TypeError, ValueError):
        return None


def _sidecar(seed: int, config: Any, version: str) -> dict[str, Any]:
    return {"format": DATASET_FORMAT, "format_version": DATASET_FORMAT_VERSION, "mm_per_px": config.mm_per_px,
            "generator": {"name": "foodvision.sim.walnut", "version": version, "seed": int(seed),
                          "parameters": config.to_dict()},
            "foodvision_version": __version__}


def write_dataset(out: str | os.PathLike, seed: int, config: Any = None, *, overwrite: bool = False,
                  progress: Progress | None = None) -> WalnutDataset:
    """Generate a synthetic dataset into the folder ``out``.

    Images go to ``out/images/NNNN_<subtype>.png``; ``labels.csv`` and
    ``dataset.json`` are written last, atomically.  ``out`` must not exist or
    be empty unless ``overwrite``, or hold the partial dataset of a writer that
    died (images only, no ``labels.csv``, its lock ``labels.csv.lock`` free):
    that one is written again over, and said so (logged at WARNING).  One
    writer per folder (:class:`foodvision.io.lock.WriterLock`).

    Parameters
    ----------
    out : path-like
    seed : int
    config : foodvision.sim.walnut.GeneratorConfig, optional
    overwrite : bool
        Replace files of an existing dataset.
    progress : callable, optional
        ``progress(done, total)`` after each image written (:mod:`foodvision._progress`).

    Returns
    -------
    WalnutDataset
        The written dataset (loaded back from its folder).
    """
    from foodvision.io.lock import WriterLock
    from foodvision.sim.walnut import GeneratorConfig

    config = config or GeneratorConfig()
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not overwrite and not _is_partial(out):
        raise FileExistsError(f"'{out}' exists and is not empty: choose another folder or pass overwrite=True "
                              "(--force)")
    out.mkdir(parents=True, exist_ok=True)
    with WriterLock(out / LABELS_FILE, "dataset folder") as lock:
        if not overwrite and any(p.name != LABELS_FILE + ".lock" for p in out.iterdir()):
            if not _is_partial(out):    # completed by another writer meanwhile
                raise FileExistsError(f"'{out}' exists and is not empty: choose another folder or pass "
                                      "overwrite=True (--force)")
            import logging

            logging.getLogger(__name__).warning(
                "'%s' holds the partial dataset of an interrupted run%s: writing it again", out,
                f" (pid {lock.stale.get('pid')}, started {lock.stale.get('started')})" if lock.stale else "")
            overwrite = True
        return _write_dataset(out, seed, config, overwrite, progress)


def _is_partial(out: Path) -> bool:
    """``out`` holds only what an interrupted :func:`write_dataset` leaves: ``images/NNNN_*.png`` (and its lock)."""
    import re

    names = {p.name for p in out.iterdir()}
    if LABELS_FILE in names or not names <= {"images", SIDECAR_FILE, LABELS_FILE + ".lock"} or \
            not (out / "images").is_dir():
        return False
    pat = re.compile(r"^\.?\d{4}_[a-z_]+\.png(\..*\.tmp)?$")
    return all(pat.match(p.name) for p in (out / "images").iterdir())


def _write_dataset(out: Path, seed: int, config: Any, overwrite: bool, progress: Progress | None) -> WalnutDataset:
    import cv2

    from foodvision.sim.walnut import GENERATOR_VERSION, generate_fragments

    (out / "images").mkdir(parents=True, exist_ok=True)
    total = _n_fragments(config)
    sub2lab = LABEL_OF_SUBTYPE
    rows = []
    for i, sub, img, _mask, _info in generate_fragments(seed, config):
        rel = f"images/{i:04d}_{sub}.png"
        ok, buf = cv2.imencode(".png", img)
        if not ok:  # pragma: no cover - cv2 failure
            raise RuntimeError(f"PNG encoding failed for {rel}")
        atomic_write_bytes(out / rel, buf.tobytes(), overwrite=overwrite)
        rows.append((rel, sub2lab[sub], sub))
        report(progress, len(rows), total)
    sio = io.StringIO()
    w = csv.writer(sio, lineterminator="\n")
    w.writerow(["path", "label", "subtype"])
    w.writerows(rows)
    atomic_write_json(out / SIDECAR_FILE, _sidecar(seed, config, GENERATOR_VERSION), overwrite=overwrite)
    atomic_write_text(out / LABELS_FILE, sio.getvalue(), overwrite=overwrite)
    return load_dataset(out, check_images=False)
