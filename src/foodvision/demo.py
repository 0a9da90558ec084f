"""``foodvision demo``: the end-to-end demonstration on the embedded simulators.

Each subsystem contributes one section through a module with a function
``run(console, out, seed, quick) -> dict`` (``out`` a folder it may write into,
the returned dict a JSON-able summary).  Sections run in data-flow order; a
failing section is reported and the demo continues, exiting non-zero at the end.

Besides the console tables, the demo logs (logger ``foodvision.demo``) the start of the
run and the end of every section at INFO, and a failing section at ERROR with its
traceback; each record carries ``run_id`` (the run folder's name) and, per section,
``section``, ``status`` and ``seconds`` as ``extra`` fields (``foodvision -v --log-json demo``).
"""

from __future__ import annotations

import importlib
import logging
import sys
import time
import traceback
from pathlib import Path

import click
from rich.console import Console

from foodvision.io.atomic import atomic_write_json, new_run_dir

logger = logging.getLogger(__name__)

# (key, title, module): module.run(console=..., out=..., seed=..., quick=...)
SECTIONS: list[tuple[str, str, str]] = [
    ("calibration_points", "Calibration from point correspondences (Tsai CCD + X-ray line-scan)",
     "foodvision.camera._demo"),
    ("rig", "Digital twin of the X-ray + laser rig: simulate and calibrate from images", "foodvision.rig._demo"),
    ("inspection", "Thickness-compensated contaminant detection on the poultry line", "foodvision.xray._demo"),
    ("walnut", "Backlit walnut: texture features, SVM-RFE and the protocol of section 5.5", "foodvision.walnut._demo"),
    ("sorter", "Real-time walnut sorter on the simulated line", "foodvision.sorter._demo"),
    ("plc", "Rejects to the PLC over Modbus TCP and OPC UA (PLC simulator)", "foodvision.plc._demo"),
]


@click.command("demo")
@click.option("--out", "out_base", type=click.Path(file_okay=False), default="foodvision-demo", show_default=True,
              help="Base folder; each demo writes into a new run-NNN folder inside it (nothing is overwritten).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every simulator.")
@click.option("--only", multiple=True, type=click.Choice([s[0] for s in SECTIONS]),
              help="Run only these sections (repeatable).")
@click.option("--full", is_flag=True, help="Longer runs (more trials, more fillets) instead of the quick defaults.")
def demo(out_base: str, seed: int, only: tuple[str, ...], full: bool) -> None:
    """Run the end-to-end demo on the embedded simulators and print its tables."""
    console = Console()
    run_dir = new_run_dir(Path(out_base))
    console.rule("[bold]foodvision demo")
    console.print(f"output folder: {run_dir}")
    run_id = run_dir.name
    logger.info("demo %s started in %s (seed %d, %s)", run_id, run_dir, seed, "full" if full else "quick",
                extra={"run_id": run_id})
    summary: dict[str, object] = {"seed": seed, "sections": {}}
    failed = []
    for key, title, module in SECTIONS:
        if only and key not in only:
            continue
        console.rule(f"[bold cyan]{title}")
        t0 = time.perf_counter()
        sec_dir = run_dir / key
        sec_dir.mkdir()
        try:
            result = importlib.import_module(module).run(console=console, out=sec_dir, seed=seed, quick=not full)
            status = "ok"
        except Exception as exc:  # a failing section must not hide the others
            console.print(f"[red]section '{key}' failed: {exc}")
            console.print(traceback.format_exc(), markup=False, highlight=False)
            result, status = {"error": str(exc)}, "failed"
            failed.append(key)
            logger.error("demo %s: section %s failed: %s", run_id, key, exc, exc_info=True,
                         extra={"run_id": run_id, "section": key, "status": status})
        dt = time.perf_counter() - t0
        logger.info("demo %s: section %s %s in %.1f s", run_id, key, status, dt,
                    extra={"run_id": run_id, "section": key, "status": status, "seconds": round(dt, 2)})
        console.print(f"[dim]{key}: {status} in {dt:.1f} s")
        summary["sections"][key] = {"status": status, "seconds": round(dt, 2), "result": result}
    atomic_write_json(run_dir / "summary.json", summary)
    console.rule()
    console.print(f"summary: {run_dir / 'summary.json'}")
    if failed:
        console.print(f"[red]failed sections: {', '.join(failed)}")
        sys.exit(1)
