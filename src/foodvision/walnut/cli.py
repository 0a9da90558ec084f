"""``foodvision walnut synth | evaluate | train | classify``.

Mounted by :mod:`foodvision.cli`.  Progress bars go to stderr and are off under
``--json`` (which prints one JSON document on stdout).  Nothing is overwritten
without ``--force``.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from foodvision._cliparams import FINITE, FiniteFloat, check_out_folder
from foodvision._progress import Progress
from foodvision.cluster.cli import client_from_options, cluster_options
from foodvision.io.atomic import json_default
from foodvision.io.cli import key_option, trust_options
from foodvision.io.images import MAX_IMAGE_PIXELS


def _echo_json(obj: Any) -> None:
    click.echo(json.dumps(obj, indent=2, default=json_default, allow_nan=False))


@contextlib.contextmanager
def _progress(description: str, total: int, quiet: bool) -> Iterator[Progress]:
    """A rich progress bar on stderr (a no-op when ``quiet``); yields ``progress(done, total)``
    (:mod:`foodvision._progress`)."""
    if quiet:
        yield lambda done, total=None: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
    from rich.progress import Progress as RichProgress

    with RichProgress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      TimeRemainingColumn(), console=Console(stderr=True), transient=False) as prog:
        task = prog.add_task(description, total=total)

        def update(done: int, total: int | None = total) -> None:
            prog.update(task, completed=done, total=total)

        yield update


#: Largest fragment diameter (pixels) ``walnut synth`` renders by default (the default dataset: 125 px).
MAX_FRAGMENT_PX = 1000
def load_trusted_model(path: str, *, allow_unsigned: bool = False, trusted_keys: tuple[str, ...] = (),
                       key_path: str | None = None, param_hint: str = "MODEL"):
    """Load a model for use: refuse one that is unsigned, wrongly signed or signed by an untrusted key unless
    ``allow_unsigned`` (a click error naming ``param_hint``); ``model.signer`` / ``signature_status`` say what was
    found."""
    from foodvision.io.cli import trusted_key_list
    from foodvision.walnut.model import WalnutModel

    keys = trusted_key_list(trusted_keys, key_path)
    try:
        return WalnutModel.load(path, require_signature=not allow_unsigned, trusted_keys=keys)
    except (ValueError, FileNotFoundError) as exc:
        raise click.BadParameter(str(exc), param_hint=param_hint) from None


def model_signature(model) -> dict[str, Any]:
    """What a run summary records of its model's signature."""
    return {"signer": model.signer, "signer_public_key": model.signer_public_key,
            "signature": model.signature_status}


def _fail(msg: str) -> None:
    raise click.ClickException(msg)


@click.command("synth")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Dataset folder to create.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the generator.")
@click.option("--difficulty", type=FiniteFloat(min=0.0), default=1.0, show_default=True,
              help="Confuser strength (1 = nominal physics, 0 = easiest).")
@click.option("--scale", type=FiniteFloat(min=0.0, min_open=True), default=1.0, show_default=True,
              help="Multiply table 5.1's counts (213/217/212/209) by this.")
@click.option("--min-size-mm", type=FiniteFloat(min=0.0, min_open=True), default=5.0, show_default=True,
              help="Smallest equal-area diameter of a fragment (chapter 7: below 5 mm on request).")
@click.option("--max-size-mm", type=FiniteFloat(min=0.0, min_open=True), default=25.0, show_default=True)
@click.option("--mm-per-px", type=FiniteFloat(min=0.0, min_open=True), default=0.2, show_default=True)
@click.option("--illumination", type=FiniteFloat(min=0.0, min_open=True), default=1.0, show_default=True,
              help="Lamp level relative to nominal (chapter 7).")
@click.option("--motion-blur-px", type=FiniteFloat(min=0.0), default=0.0, show_default=True,
              help="Belt motion during the exposure, pixels (chapter 7).")
@click.option("--force", is_flag=True, help="Write into a non-empty folder, replacing files.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout, no progress bar.")
@click.option("--max-fragment-px", type=click.IntRange(min=1), default=MAX_FRAGMENT_PX, show_default=True,
              help="Largest fragment diameter in pixels (--max-size-mm / --mm-per-px) rendered; images grow with "
                   "its square.")
def synth(out: str, seed: int, difficulty: float, scale: float, min_size_mm: float, max_size_mm: float,
          mm_per_px: float, illumination: float, motion_blur_px: float, force: bool, as_json: bool,
          max_fragment_px: int = MAX_FRAGMENT_PX) -> None:
    """Generate a synthetic backlit walnut dataset (PNG + labels.csv + dataset.json)."""
    from foodvision.io.lock import LockedError
    from foodvision.sim.walnut import DEFAULT_COUNTS, GENERATOR_VERSION, GeneratorConfig
    from foodvision.walnut.dataset import write_dataset

    if max_size_mm < min_size_mm:
        _fail(f"--max-size-mm ({max_size_mm}) must be >= --min-size-mm ({min_size_mm})")
    if max_size_mm / mm_per_px > max_fragment_px:
        _fail(f"--max-size-mm {max_size_mm} at --mm-per-px {mm_per_px} is a fragment of "
              f"{max_size_mm / mm_per_px:.0f} pixels across, over the limit of {max_fragment_px} (--max-fragment-px; "
              "an image is a few times the fragment's size, its memory grows with the square): lower the size, "
              "raise --mm-per-px, or raise --max-fragment-px")
    counts = {k: max(1, int(round(v * scale))) for k, v in DEFAULT_COUNTS.items()}
    cfg = GeneratorConfig(counts=counts, mm_per_px=mm_per_px, difficulty=difficulty, min_size_mm=min_size_mm,
                          max_size_mm=max_size_mm, illumination=illumination, motion_blur_px=motion_blur_px)
    t0 = time.perf_counter()
    try:
        with _progress("rendering fragments", sum(counts.values()), as_json) as adv:
            ds = write_dataset(out, seed, cfg, overwrite=force, progress=adv)
    except (FileExistsError, LockedError) as exc:
        _fail(str(exc))
    summary = {"out": str(Path(out)), "n_images": len(ds), "counts": ds.counts(), "seed": seed,
               "mm_per_px": mm_per_px, "generator_version": GENERATOR_VERSION, "difficulty": difficulty,
               "seconds": round(time.perf_counter() - t0, 3)}
    if as_json:
        _echo_json(summary)
    else:
        click.echo(f"wrote {len(ds)} images to {out} ({summary['seconds']:.1f} s): "
                   + ", ".join(f"{k} {v}" for k, v in ds.counts().items()))


def _load(data: str):
    from foodvision.walnut.dataset import DatasetError, load_dataset

    try:
        return load_dataset(data)
    except DatasetError as exc:
        _fail(str(exc))


def _features(ds: Any, n_jobs: int, quiet: bool):
    from foodvision.walnut.dataset import DatasetError

    try:
        with _progress("segmentation + texture features", 2 * len(ds), quiet) as adv:
            return ds.features(n_jobs=n_jobs, progress=adv)
    except DatasetError as exc:
        _fail(str(exc))


@click.command("evaluate")
@click.argument("data", type=click.Path(exists=True, file_okay=False))
@click.option("--trials", type=click.IntRange(min=1), default=100, show_default=True,
              help="Stratified random 2/3-1/3 splits.")
@click.option("--seed", type=int, default=0, show_default=True, help="Trial t uses child t of SeedSequence(seed).")
@click.option("--n-jobs", type=int, default=1, show_default=True, help="Worker processes (-1: all cores); "
              "results do not depend on it.")
@click.option("--top", "n_top", type=click.IntRange(min=1), default=6, show_default=True,
              help="Features kept by SVM-RFE.")
@click.option("--no-families", is_flag=True, help="Skip table 5.4 (each family alone).")
@click.option("--c-grid", "c_grid", type=str, default=None,
              help="Comma-separated CV grid of C (default 1,10,100).")
@click.option("--g-grid", "g_grid", type=str, default=None,
              help="Comma-separated CV grid of g, gamma = g / n_features (default 0.3,1,3).")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Write the HTML report, figures, results.json and features.csv into this folder.")
@click.option("--force", is_flag=True, help="Replace an existing report in --out.")
@click.option("--json", "as_json", is_flag=True, help="Print the results as JSON on stdout, no progress bar.")
@cluster_options
def evaluate(data: str, trials: int, seed: int, n_jobs: int, n_top: int, no_families: bool, c_grid: str | None,
             g_grid: str | None, out: str | None, force: bool, as_json: bool, scheduler: str | None,
             dask_workers: int | None) -> None:
    """Run the evaluation protocol of section 5.5 on a dataset folder (tables 5.3-5.5, fig. 5.8)."""
    from foodvision.walnut.protocol import DEFAULT_C_GRID, DEFAULT_G_GRID, ProtocolConfig
    from foodvision.walnut.protocol import evaluate as run_protocol

    if n_jobs == 0 or n_jobs < -1:
        _fail(f"--n-jobs must be a positive integer or -1, got {n_jobs}")
    grids = {}
    for flag, text, default in (("--c-grid", c_grid, DEFAULT_C_GRID), ("--g-grid", g_grid, DEFAULT_G_GRID)):
        try:
            grids[flag] = default if text is None else tuple(float(v) for v in text.split(","))
        except ValueError:
            _fail(f"{flag} must be comma-separated positive numbers, e.g. 1,10,100; got {text!r}")
        if not all(v > 0 for v in grids[flag]):
            _fail(f"{flag} must be comma-separated positive numbers, e.g. 1,10,100; got {text!r}")
    if out is not None and (Path(out) / "index.html").exists() and not force:
        _fail(f"'{Path(out) / 'index.html'}' exists: choose another --out or pass --force")
    t0 = time.perf_counter()
    ds = _load(data)
    F = _features(ds, n_jobs, as_json)
    t_feat = time.perf_counter() - t0
    cfg = ProtocolConfig(n_trials=trials, n_top=n_top, families=not no_families, C_grid=grids["--c-grid"],
                         g_grid=grids["--g-grid"])
    try:
        with client_from_options(scheduler, dask_workers, quiet=as_json) as client, \
                _progress("trials", trials, as_json) as adv:
            res = run_protocol(F, ds.labels, config=cfg, seed=seed, n_jobs=n_jobs, progress=adv, client=client)
    except ValueError as exc:
        _fail(str(exc))
    res["dataset"] = {"path": str(ds.root), "counts": ds.counts(), "mm_per_px": ds.mm_per_px,
                      "generator": ds.meta.get("generator")}
    res["feature_seconds"] = round(t_feat, 3)
    res["total_seconds"] = round(time.perf_counter() - t0, 3)
    if out is not None:
        from foodvision.io.atomic import atomic_write_text
        from foodvision.texture import FEATURE_NAMES
        from foodvision.walnut.report import write_report

        path = write_report(res, out, dataset=ds, overwrite=force)
        rows = ["path,label,subtype," + ",".join(FEATURE_NAMES)]
        rows += [f"{p},{lab},{sub}," + ",".join(repr(float(v)) for v in f)
                 for p, lab, sub, f in zip(ds.paths, ds.labels, ds.subtypes, F)]
        atomic_write_text(Path(out) / "features.csv", "\n".join(rows) + "\n", overwrite=force)
        res["report"] = str(path)
    if as_json:
        _echo_json(res)
    else:
        from rich.console import Console

        from foodvision.walnut.report import print_tables

        con = Console()
        print_tables(con, res)
        con.print(f"{trials} trials in {res['seconds']:.1f} s (features {t_feat:.1f} s)"
                  + (f"; report: {res['report']}" if out else ""))


@click.command("train")
@click.argument("data", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="Model file to write (.skops).")
@click.option("--n-features", type=click.IntRange(min=1), default=6, show_default=True,
              help="Features kept by SVM-RFE.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seeds the cross-validation splits.")
@click.option("--n-jobs", type=click.IntRange(min=1), default=1, show_default=True,
              help="Feature extraction workers.")
@click.option("--force", is_flag=True, help="Replace an existing model file.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout, no progress bar.")
@key_option
def train(data: str, out: str, n_features: int, seed: int, n_jobs: int, force: bool, as_json: bool,
          key_path: str | None = None) -> None:
    """Train a shell/meat model on a dataset folder and save it (versioned, safe skops file, signed)."""
    from foodvision.io.signing import KeyFileError, default_key_path, fingerprint, public_key_hex, resolve_key
    from foodvision.walnut.model import train_model

    if Path(out).exists() and not force:
        _fail(f"'{out}' exists: choose another --out or pass --force")
    check_out_folder(out, "--out")
    try:
        key, _ = resolve_key(key_path or "default")      # before the work: a bad key file wastes no training
    except (KeyFileError, OSError) as exc:
        _fail(f"--key: {exc}")
    ds = _load(data)
    F = _features(ds, n_jobs, as_json)
    try:
        model = train_model(F, ds.labels, n_features=n_features, seed=seed, mm_per_px=ds.mm_per_px,
                            metadata={"dataset": str(ds.root), "dataset_counts": ds.counts()})
        model.save(out, overwrite=force, key=key)
    except (ValueError, FileExistsError) as exc:
        _fail(str(exc))
    signer = fingerprint(public_key_hex(key))
    summary = {"model": str(out), "sha256": model.sha256, "signer": signer,
               "key": str(key_path or default_key_path()), "feature_names": list(model.feature_names),
               "C": model.metadata["C"], "gamma": model.metadata["gamma"],
               "cv_accuracy": model.metadata["cv_accuracy"], "oof_accuracy": model.metadata["oof_accuracy"],
               "n_samples": model.metadata["n_samples"],
               "threshold_shell_recall_0.99": model.threshold_for_shell_recall(0.99)}
    if as_json:
        _echo_json(summary)
    else:
        click.echo(f"model {out} (sha256 {model.sha256[:16]}..., signed by {signer}): "
                   f"features {', '.join(model.feature_names)}; "
                   f"out-of-fold accuracy {100 * summary['oof_accuracy']:.2f} %")


@click.command("classify")
@click.argument("model_path", metavar="MODEL", type=click.Path(exists=True, dir_okay=False))
@click.argument("images", nargs=-1, required=True, type=click.Path())
@click.option("--threshold", type=FINITE, default=None, help="Decision threshold (default 0, the SVM's own).")
@click.option("--shell-recall", type=FiniteFloat(0.0, 1.0, min_open=True), default=None,
              help="Choose the threshold for this out-of-fold shell recall instead.")
@click.option("--json", "as_json", is_flag=True, help="Print results as JSON on stdout, no progress bar.")
@click.option("--max-pixels", type=click.IntRange(min=1), default=MAX_IMAGE_PIXELS, show_default=True,
              help="Largest image (width x height) classified; a larger one is an error entry.")
@trust_options
def classify(model_path: str, images: tuple[str, ...], threshold: float | None, shell_recall: float | None,
             as_json: bool, max_pixels: int = MAX_IMAGE_PIXELS, allow_unsigned: bool = False,
             trusted_keys: tuple[str, ...] = ()) -> None:
    """Classify backlit fragment images (largest fragment of each) with a trained model.

    An image that cannot be read or holds no fragment is reported (status
    "error") and the others are still classified; the exit code is then 1.
    """
    from foodvision.walnut.dataset import DatasetError, read_image
    from foodvision.walnut.segmentation import segment_fragments

    if threshold is not None and shell_recall is not None:
        _fail("give --threshold or --shell-recall, not both")
    model = load_trusted_model(model_path, allow_unsigned=allow_unsigned, trusted_keys=trusted_keys)
    if model.signature_status != "valid":
        click.echo(f"warning: model {model_path} signature {model.signature_status} (--allow-unsigned)", err=True)
    thr = 0.0 if threshold is None else float(threshold)
    if shell_recall is not None:
        thr = model.threshold_for_shell_recall(shell_recall)
    results = []
    with _progress("classifying", len(images), as_json) as adv:
        for p in images:
            rec: dict[str, Any] = {"path": p}
            try:
                img = read_image(p, max_pixels=max_pixels)
                lab, n = segment_fragments(img)
                if n == 0:
                    raise ValueError("no fragment darker than the backlight found")
                score = float(model.score_fragments([img], [lab == 1])[0])
                rec.update(status="ok", label="shell" if score >= thr else "meat", score=score, n_fragments=n)
            except (DatasetError, ValueError) as exc:
                rec.update(status="error", error=str(exc))
            except MemoryError:
                rec.update(status="error", error=f"image '{p}' needs more memory than is available; lower "
                                                 "--max-pixels or free memory")
            results.append(rec)
            adv(len(results), len(images))
    n_err = sum(r["status"] != "ok" for r in results)
    if as_json:
        _echo_json({"model": model_path, "model_sha256": model.sha256, "model_signature": model_signature(model),
                    "threshold": thr,
                    "feature_names": list(model.feature_names), "results": results, "errors": n_err})
    else:
        for r in results:
            if r["status"] == "ok":
                click.echo(f"{r['path']}\t{r['label']}\t{r['score']:+.3f}")
            else:
                click.echo(f"{r['path']}\tERROR\t{r['error']}", err=True)
    if n_err:
        sys.exit(1)
