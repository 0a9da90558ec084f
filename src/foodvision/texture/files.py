"""Texture features of image files: reading, and one CSV row per image.

Used by ``foodvision texture features`` both here and on Dask workers, so that the
local and the distributed output are the same function of the same files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from foodvision.io.images import MAX_IMAGE_PIXELS, ImageFileError, check_image_file, pillow_limit

__all__ = ["IMAGE_SUFFIXES", "expand_paths", "feature_rows", "read_grey_uint8"]

IMAGE_SUFFIXES = (".tif", ".tiff", ".png", ".bmp", ".jpg", ".jpeg", ".pgm")


def expand_paths(paths: Sequence[str | Path]) -> list[Path]:
    """Files among ``paths``, and the images found (sorted, recursively) in folders among them."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*") if q.suffix.lower() in IMAGE_SUFFIXES))
        else:
            out.append(p)
    return out


def read_grey_uint8(path: str | Path, *, max_pixels: int | None = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Read an 8-bit grey image (TIFF via tifffile, others via Pillow); RGB is converted to grey.

    ``max_pixels``: largest width x height read (None: no limit); the header is checked first
    (:func:`foodvision.io.images.check_image_file`), so nothing large is decoded.

    Raises
    ------
    TypeError
        The image is not 8-bit.
    ImageFileError
        Naming the file: a folder, not an image, truncated, multi-page, or over ``max_pixels``.
    """
    path = Path(path)
    check_image_file(path, max_pixels=max_pixels)
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        try:
            img = np.asarray(tifffile.imread(path))
        except Exception as exc:  # truncated strips, bad tags...: name the file
            raise ImageFileError(f"image '{path}' cannot be read: it is corrupt or truncated "
                                 f"({type(exc).__name__}: {str(exc)[:200]})") from None
        if img.ndim == 3 and img.shape[-1] in (3, 4):
            from skimage.color import rgb2gray
            from skimage.util import img_as_ubyte

            img = img_as_ubyte(rgb2gray(img[..., :3]))
    else:
        from PIL import Image

        try:
            with pillow_limit(max_pixels), Image.open(path) as im:
                img = np.asarray(im.convert("L") if im.mode not in ("L", "I;16", "I") else im)
        except (OSError, Image.DecompressionBombError) as exc:
            raise ImageFileError(f"image '{path}' cannot be read: {exc}") from None
    if img.dtype != np.uint8:
        raise TypeError(f"{path.name}: expected an 8-bit grey image, got dtype {img.dtype}; convert it to 8 bits")
    return img


def feature_rows(paths: Sequence[str | Path], names: Sequence[str], mask_from_background: bool = False,
                 n_jobs: int = 1, max_pixels: int | None = MAX_IMAGE_PIXELS) -> list[list[str]]:
    """One CSV row ``[path, status, *features]`` per image of ``paths``, in order.

    Parameters
    ----------
    paths : sequence of path-like
        Image files (a chunk of the input).
    names : sequence of str
        Feature names, in column order (see :func:`foodvision.texture.resolve_features`).
    mask_from_background : bool
        Segment each image with Otsu's threshold (else the whole image is foreground).
    n_jobs : int
        Threads of :func:`foodvision.texture.extract_batch`.
    max_pixels : int or None
        Largest image read (:func:`read_grey_uint8`); a larger one is an error row.

    Returns
    -------
    list of list of str
        ``status`` is ``"ok"`` or ``"error: ..."`` (unreadable file, fragment without
        interior pixels); a failed row's features are empty strings and the other
        images are still computed.  Values are ``repr(float)``, so they round-trip.
    """
    from foodvision.texture import extract_batch
    from foodvision.texture.background import otsu_foreground

    names = list(names)
    images, masks, status = [], [], []
    for f in paths:
        try:
            img = read_grey_uint8(f, max_pixels=max_pixels)
            images.append(img)
            masks.append(otsu_foreground(img) if mask_from_background else None)
            status.append("ok")
        except Exception as exc:  # unreadable file: flag the row, keep going
            images.append(np.zeros((3, 3), np.uint8))
            masks.append(None)
            status.append(f"error: {exc}")
    values = extract_batch(images, masks, features=names, n_jobs=n_jobs, errors="nan")
    rows = []
    for i, f in enumerate(paths):
        if status[i] == "ok" and np.isnan(values[i]).all():
            # re-run alone to get the reason (bad fragment, e.g. no interior pixel)
            try:
                extract_batch([images[i]], [masks[i]], features=names)
            except (TypeError, ValueError) as exc:
                status[i] = f"error: {exc}"
        if status[i] != "ok":
            rows.append([str(f), status[i]] + [""] * len(names))
        else:
            rows.append([str(f), "ok"] + [repr(float(v)) for v in values[i]])
    return rows
