"""``foodvision texture``: texture features of image files.

    foodvision texture features PATHS... --out features.csv [--mask-from-background]
        [--features NAME,...] [--n-jobs N] [--force] [--json]

One CSV row per image: ``path``, ``status`` (``ok`` or the error, e.g. for an
unreadable file or a fragment without interior pixels; such a row's features
are empty and the run goes on), then the features in FEATURE_NAMES order (or
the ``--features`` order).  The CSV is written atomically and an existing file
is not replaced without ``--force``.  Folders among PATHS are searched for
.tif/.tiff/.png/.bmp/.jpg images (sorted).
"""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

import click
import numpy as np

IMAGE_SUFFIXES = (".tif", ".tiff", ".png", ".bmp", ".jpg", ".jpeg", ".pgm")


def _expand(paths: tuple[str, ...]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*") if q.suffix.lower() in IMAGE_SUFFIXES))
        else:
            out.append(p)
    return out


def read_grey_uint8(path: Path) -> np.ndarray:
    """Read an 8-bit grey image (TIFF via tifffile, others via Pillow); RGB is converted to grey."""
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        img = np.asarray(tifffile.imread(path))
        if img.ndim == 3 and img.shape[-1] in (3, 4):
            from skimage.color import rgb2gray
            from skimage.util import img_as_ubyte

            img = img_as_ubyte(rgb2gray(img[..., :3]))
    else:
        from PIL import Image

        with Image.open(path) as im:
            img = np.asarray(im.convert("L") if im.mode not in ("L", "I;16", "I") else im)
    if img.dtype != np.uint8:
        raise TypeError(f"{path.name}: expected an 8-bit grey image, got dtype {img.dtype}; convert it to 8 bits")
    return img


@click.group("texture")
def texture() -> None:
    """Rotation-invariant texture features (section 5.3)."""


@texture.command("features")
@click.argument("paths", nargs=-1, required=True, type=click.Path(exists=True))
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="CSV file to write.")
@click.option("--mask-from-background", is_flag=True,
              help="Segment each image with Otsu's threshold (foreground = largest component of the class "
                   "not on the border); default: the whole image is foreground.")
@click.option("--features", "features", default=None,
              help="Comma-separated subset of feature or family names (default: all 56).")
@click.option("--n-jobs", type=int, default=1, show_default=True, help="Threads (-1: all cores).")
@click.option("--force", is_flag=True, help="Replace an existing --out file.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout; no progress bar.")
def features_cmd(paths: tuple[str, ...], out: str, mask_from_background: bool, features: str | None,
                 n_jobs: int, force: bool, as_json: bool) -> None:
    """Compute the texture features of PATHS (images or folders) into a CSV file."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from foodvision.io.atomic import atomic_write_text
    from foodvision.texture import extract_batch, resolve_features
    from foodvision.texture.background import otsu_foreground

    if n_jobs == 0 or n_jobs < -1:
        raise click.BadParameter(f"must be a positive number of threads or -1 (all cores), got {n_jobs}",
                                 param_hint="--n-jobs")
    out_path = Path(out)
    if out_path.exists() and not force:
        raise click.UsageError(f"--out {out_path} exists: pass --force to replace it or choose another file")
    try:
        subset = None if features is None else [f.strip() for f in features.split(",") if f.strip()]
        names = resolve_features(subset).names
    except (TypeError, ValueError) as exc:
        raise click.BadParameter(str(exc), param_hint="--features") from None
    files = _expand(paths)
    if not files:
        raise click.UsageError("no image files found in PATHS")

    rows: list[list[str]] = []
    n_bad = 0
    err = Console(stderr=True)
    progress = Progress(TextColumn("texture features"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                        console=err, disable=as_json, transient=False)
    chunk = 64
    with progress:
        task = progress.add_task("features", total=len(files))
        for lo in range(0, len(files), chunk):
            batch = files[lo:lo + chunk]
            images, masks, status = [], [], []
            for f in batch:
                try:
                    img = read_grey_uint8(f)
                    images.append(img)
                    masks.append(otsu_foreground(img) if mask_from_background else None)
                    status.append("ok")
                except Exception as exc:  # unreadable file: flag the row, keep going
                    images.append(np.zeros((3, 3), np.uint8))
                    masks.append(None)
                    status.append(f"error: {exc}")
            values = extract_batch(images, masks, features=names, n_jobs=n_jobs, errors="nan",
                                   progress=lambda done, _total, lo=lo: progress.update(task, completed=lo + done))
            for i, f in enumerate(batch):
                if status[i] == "ok" and np.isnan(values[i]).all():
                    # re-run alone to get the reason (bad fragment, e.g. no interior pixel)
                    try:
                        extract_batch([images[i]], [masks[i]], features=names)
                    except (TypeError, ValueError) as exc:
                        status[i] = f"error: {exc}"
                if status[i] != "ok":
                    n_bad += 1
                    rows.append([str(f), status[i]] + [""] * len(names))
                else:
                    rows.append([str(f), "ok"] + [repr(float(v)) for v in values[i]])
            progress.update(task, completed=lo + len(batch))

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["path", "status", *names])
    w.writerows(rows)
    atomic_write_text(out_path, buf.getvalue(), overwrite=force)
    summary = {"out": str(out_path), "n_images": len(files), "n_ok": len(files) - n_bad, "n_failed": n_bad,
               "n_features": len(names)}
    if as_json:
        click.echo(json.dumps(summary))
    else:
        err.print(f"wrote {len(files)} rows ({n_bad} failed) x {len(names)} features to {out_path}")
    if n_bad == len(files):
        sys.exit(1)
