"""``foodvision archive inspect``: re-inspect archived recordings, locally or on a Dask cluster."""

from __future__ import annotations

import json
import sys

import click

from foodvision.cluster.cli import client_from_options, cluster_options
from foodvision.records.options import check_db_options, db_options
from foodvision.xray.cli import inspection_options

__all__ = ["archive"]


@click.group("archive")
def archive() -> None:
    """Batch work over archived shift recordings."""


@archive.command("inspect")
@click.argument("recordings", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False))
@click.option("--rig", "rig_json", required=True, type=click.Path(exists=True, dir_okay=False),
              help="Calibrated rig (RIG.json of 'rig calibrate'), sent once to every worker.")
@click.option("--out", required=True, type=click.Path(file_okay=False),
              help="Output folder: one sub-folder per recording (as 'rig inspect --out'), archive.json, index.html.")
@inspection_options
@cluster_options
@db_options
def inspect_cmd(recordings, rig_json, out, segment, belt_speed, false_alarm_rate, min_size, no_report, force,
                as_json, scheduler, dask_workers, db=None, line_id=None, lot=None, product_code=None,
                no_rig_check=False):
    """Inspect every recording of RECORDINGS with one rig; merge the results (one audit log per recording)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from foodvision.archive.inspect import inspect_archive
    from foodvision.xray.pipeline import InspectorConfig

    err = Console(stderr=True)
    for name, v in (("--belt-speed", belt_speed), ("--false-alarm-rate", false_alarm_rate)):
        if not (v == v and abs(v) != float("inf") and v > 0):
            raise click.BadParameter(f"expected a finite number > 0, got {v}", param_hint=name)
    try:
        cfg = InspectorConfig(false_alarm_rate=false_alarm_rate, min_size_px=min_size, save_crops="all")
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--false-alarm-rate / --min-size") from None
    dbopts = None
    check_db_options(db, line_id, lot, product_code)
    if db is not None:
        import hashlib
        from pathlib import Path

        try:
            from foodvision.records.database import create_engine, upgrade
        except ImportError as exc:
            raise click.UsageError(f"--db: {exc}") from None
        try:                                      # reachable and migrated once, before any worker writes
            engine = create_engine(db)
            upgrade(engine)
            engine.dispose()
        except Exception as exc:  # noqa: BLE001 - any driver error is a bad --db
            raise click.UsageError(f"--db {db}: {exc}") from None
        dbopts = {"url": db, "line_id": line_id, "lot": lot, "product_code": product_code,
                  "calibration_sha256": hashlib.sha256(Path(rig_json).read_bytes()).hexdigest()}
    with client_from_options(scheduler, dask_workers, quiet=as_json) as client:
        prog = Progress(TextColumn("recordings"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        console=err, disable=as_json, transient=True)
        try:
            with prog:
                task = prog.add_task("recordings", total=len(recordings))
                doc = inspect_archive(recordings, rig_json, out, client=client, config=cfg,
                                      belt_speed_m_s=belt_speed, segment=segment, force=force,
                                      report_html=not no_report, db=dbopts, rig_check=not no_rig_check,
                                      progress=lambda d, t: prog.update(task, completed=d, total=t))
        except (FileExistsError, FileNotFoundError, ValueError, KeyError) as exc:
            err.print(f"[red]error:[/red] {exc}")
            sys.exit(2)
    if as_json:
        click.echo(json.dumps(doc, default=float))
    else:
        con = Console()
        for s in doc["recordings"]:
            bone = (s.get("detection") or {}).get("bone", {}).get("recall_ge_2mm")
            con.print(f"{s['output']}: products {s['products']}, rejected {s['rejected']}, bone recall >= 2 mm "
                      f"{'-' if bone is None else f'{bone:.3f}'}, audit log ok: {s['audit']['ok']}")
        for f in doc["failures"]:
            con.print(f"[red]not inspected[/red] {f['recording']}: {f['error']}")
        bone = (doc.get("detection") or {}).get("bone", {}).get("recall_ge_2mm")
        fp = doc.get("false_positive_fillets")
        con.print(f"merged: {len(doc['recordings'])} recordings, products {doc['products']}, rejected "
                  f"{doc['rejected']}, bone recall >= 2 mm {'-' if bone is None else f'{bone:.3f}'}, "
                  f"false-positive fillets {'-' if fp is None else f'{fp:.3f}'}")
        if doc.get("report"):
            con.print(f"report: {doc['report']}")
    if doc["failures"]:
        sys.exit(1)
