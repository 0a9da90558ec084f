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

from foodvision._cliparams import check_out_folder
from foodvision.cluster.cli import client_from_options, cluster_options
from foodvision.io.images import MAX_IMAGE_PIXELS
from foodvision.texture.files import IMAGE_SUFFIXES, expand_paths, read_grey_uint8  # noqa: F401 (public names)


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
@click.option("--max-pixels", type=click.IntRange(min=1), default=MAX_IMAGE_PIXELS, show_default=True,
              help="Largest image (width x height) computed; a larger one is an error row (memory grows "
                   "~30 bytes per pixel).")
@cluster_options
def features_cmd(paths: tuple[str, ...], out: str, mask_from_background: bool, features: str | None,
                 n_jobs: int, force: bool, as_json: bool, scheduler: str | None, dask_workers: int | None,
                 max_pixels: int = MAX_IMAGE_PIXELS) -> None:
    """Compute the texture features of PATHS (images or folders) into a CSV file."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from foodvision.cluster.tasks import map_ordered
    from foodvision.io.atomic import atomic_write_text
    from foodvision.texture import resolve_features
    from foodvision.texture.files import feature_rows

    if n_jobs == 0 or n_jobs < -1:
        raise click.BadParameter(f"must be a positive number of threads or -1 (all cores), got {n_jobs}",
                                 param_hint="--n-jobs")
    out_path = Path(out)
    if out_path.exists() and not force:
        raise click.UsageError(f"--out {out_path} exists: pass --force to replace it or choose another file")
    check_out_folder(out_path, "--out")
    try:
        subset = None if features is None else [f.strip() for f in features.split(",") if f.strip()]
        names = resolve_features(subset).names
    except (TypeError, ValueError) as exc:
        raise click.BadParameter(str(exc), param_hint="--features") from None
    files = expand_paths(paths)
    if not files:
        raise click.UsageError("no image files found in PATHS")

    err = Console(stderr=True)
    progress = Progress(TextColumn("texture features"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                        console=err, disable=as_json, transient=False)
    chunk = 64
    chunks = [[str(f) for f in files[lo:lo + chunk]] for lo in range(0, len(files), chunk)]
    rows: list[list[str]] = []
    with client_from_options(scheduler, dask_workers, quiet=as_json) as client, progress:
        task = progress.add_task("features", total=len(files))
        if client is None:
            for batch in chunks:
                rows.extend(feature_rows(batch, names, mask_from_background, n_jobs, max_pixels))
                progress.advance(task, len(batch))
        else:
            # images are read on the workers, by path; rows come back in input order
            done_rows = [0]

            def advance(done: int, total: int | None) -> None:
                n = sum(len(c) for c in chunks[:done])
                progress.advance(task, n - done_rows[0])
                done_rows[0] = n

            for part in map_ordered(client, feature_rows, chunks, shared=(names, mask_from_background, 1, max_pixels),
                                    progress=advance, key="texture-features"):
                rows.extend(part)
    n_bad = sum(r[1] != "ok" for r in rows)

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
