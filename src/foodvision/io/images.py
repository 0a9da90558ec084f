"""Checks of an image file before it is decoded: what it is, how big, how many pages.

Every command that reads image files given by a user (``walnut classify``,
``texture features``) looks at the file's header first, so that a folder, a
multi-page TIFF, or an image too large to process is refused with a message
naming the file, before any pixel is decoded (a 20000 x 20000 image needs 400 MB
as uint8 and over 4 GB in the texture features' float intermediates).

The limit, :data:`MAX_IMAGE_PIXELS` (25 megapixels, e.g. 5000 x 5000), is raised
per command with ``--max-pixels``.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["MAX_IMAGE_PIXELS", "ImageFileError", "ImageHeader", "check_image_file", "pillow_limit"]

#: Largest image (width x height, pixels) read by default: 25 megapixels.
MAX_IMAGE_PIXELS = 25_000_000


class ImageFileError(ValueError):
    """An image file that cannot or must not be read (names the file and the reason)."""


@dataclass(frozen=True)
class ImageHeader:
    """What an image file's header says: ``width``, ``height`` (pixels) and ``pages`` (images in the file)."""

    width: int
    height: int
    pages: int


def _header(path: Path) -> ImageHeader:
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        with tifffile.TiffFile(path) as tf:
            page = tf.pages[0]
            return ImageHeader(width=int(page.imagewidth), height=int(page.imagelength), pages=len(tf.pages))
    from PIL import Image

    with pillow_limit(None), Image.open(path) as im:  # header only; our own limit is checked by the caller
        return ImageHeader(width=int(im.size[0]), height=int(im.size[1]), pages=int(getattr(im, "n_frames", 1)))


@contextlib.contextmanager
def pillow_limit(max_pixels: int | None) -> Iterator[None]:
    """Within the block, Pillow's decompression-bomb limit is ``max_pixels`` (None: off) instead of its
    default (89 megapixels warn, 179 error), so that one limit, ours, applies (:func:`check_image_file`)."""
    from PIL import Image

    saved = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None if max_pixels is None else max(int(max_pixels), 1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            yield
    finally:
        Image.MAX_IMAGE_PIXELS = saved


def check_image_file(path: str | os.PathLike, *, max_pixels: int | None = MAX_IMAGE_PIXELS) -> ImageHeader:
    """Check that ``path`` is one readable image of at most ``max_pixels`` pixels, from its header.

    Parameters
    ----------
    path : path-like
        An image file (TIFF, PNG, BMP, JPEG, PGM...).
    max_pixels : int or None
        Largest ``width * height``; None: no limit.

    Returns
    -------
    ImageHeader

    Raises
    ------
    ImageFileError
        The path does not exist or is a folder; the file is not an image, is truncated in its
        header, holds more than one page (a multi-page TIFF: only its first page would be used),
        or is larger than ``max_pixels`` (with how to raise the limit).  Each message names the file.
    """
    path = Path(path)
    if path.is_dir():
        raise ImageFileError(f"'{path}' is a folder, not an image file: give the image files in it "
                             f"(e.g. '{path}/*.png')")
    if not path.is_file():
        raise ImageFileError(f"image '{path}' does not exist" if not path.exists()
                             else f"'{path}' is not a regular file (a device or pipe), not an image")
    if max_pixels is not None and (not isinstance(max_pixels, int) or max_pixels < 1):
        raise ValueError(f"max_pixels must be a positive integer or None, got {max_pixels!r}")
    try:
        h = _header(path)
    except Exception as exc:  # Pillow and tifffile raise many types on bad files
        raise ImageFileError(f"image '{path}' cannot be read: it is not an image or is truncated "
                             f"({type(exc).__name__}: {str(exc)[:200]})") from None
    if h.pages > 1:
        raise ImageFileError(f"image '{path}' holds {h.pages} pages (a multi-page file); only single images are "
                             "read, so its pages would be ignored: save each page as its own file")
    if max_pixels is not None and h.width * h.height > max_pixels:
        raise ImageFileError(f"image '{path}' is {h.width} x {h.height} = {h.width * h.height / 1e6:.1f} megapixels, "
                             f"over the limit of {max_pixels / 1e6:g} megapixels; pass --max-pixels "
                             f"{h.width * h.height} (or more) to process it (memory grows with its size)")
    return h
