"""``foodvision walnut sort``: the real-time sorter on the simulated line."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from foodvision._cliparams import FINITE, FiniteFloat
from foodvision.io.atomic import new_run_dir, remove_if_empty
from foodvision.io.cli import key_option, trust_options
from foodvision.plc.cli import plc_option, scada_option, start_scada, stop_scada
from foodvision.records.options import db_options, records_line, records_observer
from foodvision.web.cli import finish_live, serve_options

__all__ = ["sort"]


@click.command("sort")
@click.option("--simulate", is_flag=True, help="Take the line blocks from the simulated line-scan conveyor "
              "(the only source in this build; a camera driver would be another source).")
@click.option("--seconds", type=FiniteFloat(min=0, min_open=True), default=10.0, show_default=True,
              help="Seconds of belt to run.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the simulated line.")
@click.option("--model", "model_path", type=click.Path(exists=True, dir_okay=False),
              help="Trained model (foodvision walnut train). Default: a model trained on the simulated line, "
                   "cached in ~/.cache/foodvision (or $FOODVISION_CACHE).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object (no progress bar).")
@click.option("--out", "out_base", type=click.Path(file_okay=False), default="foodvision-sort", show_default=True,
              help="Base folder; each run writes audit.jsonl and summary.json into a new run-NNN folder inside.")
@click.option("--audit", "audit_path", type=click.Path(dir_okay=False),
              help="Audit log path (default: RUN/audit.jsonl). An existing file is an error unless --force.")
@click.option("--force", is_flag=True, help="Move an existing audit log given with --audit aside (kept as "
              "LOG.old-NNN, never deleted) and start a new one.")
@click.option("--target-shell-recall", type=FiniteFloat(0, 1, min_open=True), default=0.999, show_default=True,
              help="Operating point: threshold with at least this out-of-fold shell recall.")
@click.option("--threshold", type=FINITE, default=None, help="Explicit decision threshold (overrides the target).")
@click.option("--rate", "arrival_rate", type=FiniteFloat(min=0, min_open=True), default=200.0,
              show_default=True, help="Fragments per second from the feeder.")
@click.option("--speed", type=FiniteFloat(min=0, min_open=True), default=1.0, show_default=True,
              help="Belt speed, m/s (the line rate follows it).")
@click.option("--valve-latency-ms", type=FiniteFloat(min=0), default=10.0, show_default=True,
              help="Valve latency of the machine, ms.")
@click.option("--nozzle-distance-mm", type=FiniteFloat(min=0, min_open=True), default=150.0, show_default=True,
              help="Camera line to nozzle line, mm.")
@click.option("--bad-block-rate", type=FiniteFloat(0, 1), default=0.0, show_default=True,
              help="Probability of a faulty block (dropped, dark or saturated) on the simulated line.")
@click.option("--late-policy", type=click.Choice(["reject", "accept"]), default="reject", show_default=True,
              help="What a decision that comes too late does.")
@click.option("--live", is_flag=True, help="Show a live terminal dashboard (stderr).")
@click.option("--n-jobs", type=int, default=1, show_default=True, help="Feature extraction threads.")
@click.option("--camera", "camera_uri", default=None, metavar="URI",
              help="Take the line blocks from this camera (pylon://SERIAL, pylon://emulator); with --simulate, the "
                   "simulated conveyor's blocks go through the camera stack (an emulated device's image feed).")
@click.option("--line-config", "line_config_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Line configuration file (TOML, docs/line-config.md): camera, encoder, nozzles, model.")
@click.option("--recording", "recording", type=click.Path(exists=True, file_okay=False), default=None,
              help="Replay a shift store (foodvision record), complete or not: decisions and audit, no truth.")
@click.option("--lines-per-frame", type=click.IntRange(min=1), default=128, show_default=True,
              help="Camera lines per frame (one sorter block) with --camera.")
@click.option("--render", "render", type=click.Choice(["process", "prerender", "inline"]), default="process",
              show_default=True,
              help="With --simulate: render the simulated belt in a producer process running ahead of the sorter "
                   "(bounded shared-memory ring), all of it before the loop (memory grows with --seconds), or "
                   "inline in the loop. Decisions are the same; the summary's loop_fragments_per_s and "
                   "render_wait_seconds show the difference.")
@click.option("--trigger-source", default="Line1", show_default=True,
              help="Frame-start trigger of a live camera (the encoder input); 'Software' for an emulated device.")
@key_option
@trust_options
@db_options
@plc_option
@scada_option
@serve_options
def sort(simulate: bool, seconds: float, seed: int, model_path: str | None, as_json: bool, out_base: str,
         audit_path: str | None, force: bool, target_shell_recall: float, threshold: float | None,
         arrival_rate: float, speed: float, valve_latency_ms: float, nozzle_distance_mm: float,
         bad_block_rate: float, late_policy: str, live: bool, n_jobs: int, camera_uri: str | None,
         line_config_path: str | None, recording: str | None, lines_per_frame: int, trigger_source: str,
         render: str = "process", db: str | None = None, line_id: str | None = None, lot: str | None = None,
         product_code: str | None = None, plc_uri: str | None = None, scada_at: tuple[str, int] | None = None,
         key_path: str | None = None, allow_unsigned: bool = False, trusted_keys: tuple[str, ...] = (),
         **web) -> None:
    """Run the real-time walnut sorter and account for every fragment.

    Prints (or with --json writes to stdout) fragments, fragments_per_s, realtime_factor, shells,
    shell_escapes, meats, meat_lost, latency_ms_p99, decisions_logged, mistimed_rejects and
    shell_pieces_per_ton_meat; every decision is in the signed, hash-chained audit log
    (check it with `foodvision audit verify LOG`).  Every input (model and its signature, line
    configuration, camera, recording) is checked before any output is touched; a failed start
    leaves no empty run folder; a run whose audit log does not verify exits 1.
    """
    from rich.console import Console

    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.dashboard import Dashboard
    from foodvision.sorter.pipeline import SorterConfig
    from foodvision.sorter.simulate import simulate_sort
    from foodvision.sorter.training import default_model
    from foodvision.walnut.cli import load_trusted_model, model_signature

    err = Console(stderr=True, quiet=as_json)
    line_file = None
    if line_config_path is not None:
        from foodvision.io.lineconfig import LineConfigError, load_line_config

        try:
            line_file = load_line_config(line_config_path)
            if line_file.line.kind != "walnut":
                raise LineConfigError(f"{line_config_path}: line.kind is {line_file.line.kind!r}; walnut sort "
                                      "needs a walnut line")
            entry = line_file.camera("main" if "main" in line_file.cameras else None)
        except LineConfigError as exc:
            raise click.BadParameter(str(exc), param_hint="--line-config") from None
        if camera_uri is None and not simulate and recording is None:
            camera_uri = entry.uri
        if model_path is None and line_file.model is not None:
            model_path = str(line_file.model)
        enc, noz = line_file.encoder, line_file.nozzles
        speed = enc.nominal_speed_m_s
        if noz is not None:
            nozzle_distance_mm, valve_latency_ms = noz.distance_mm, noz.valve_latency_ms
    if not simulate and camera_uri is None and recording is None:
        raise click.UsageError("no line source given: pass --simulate to run on the simulated conveyor, "
                               "--camera URI for a camera (see 'foodvision camera list') or --recording STORE")
    if recording is not None and (simulate or camera_uri is not None):
        raise click.UsageError("--recording replays a store: give it without --simulate or --camera")
    store = None
    if recording is not None:
        from foodvision.io.store import ShiftStore, StoreError

        try:
            store = ShiftStore(recording)
        except StoreError as exc:
            raise click.BadParameter(str(exc), param_hint="--recording") from None
    if camera_uri is not None:
        from foodvision.acquire.pylon import parse_uri

        try:
            parse_uri(camera_uri)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--camera") from None
    geometry = {}
    if line_file is not None:
        cam_entry = line_file.camera("main" if "main" in line_file.cameras else None)
        geometry = {"mm_per_px": line_file.encoder.mm_per_count,
                    "belt_width_mm": cam_entry.width * line_file.encoder.mm_per_count,
                    "block_lines": cam_entry.lines_per_frame}
        if line_file.nozzles is not None:
            geometry["n_nozzles"] = line_file.nozzles.count
    line_cfg = LineConfig(arrival_rate_hz=arrival_rate, belt_speed_m_s=speed, valve_latency_s=valve_latency_ms / 1e3,
                          nozzle_distance_mm=nozzle_distance_mm, bad_block_rate=bad_block_rate, **geometry)
    mpath = None
    if model_path is not None:
        model = load_trusted_model(model_path, allow_unsigned=allow_unsigned, trusted_keys=trusted_keys,
                                   key_path=key_path, param_hint="--model")
        err.print(f"model {model_path} ({model.sha256[:12]}..., signature {model.signature_status}"
                  f"{', signer ' + model.signer if model.signer else ''})")
    else:
        from rich.progress import Progress

        with Progress(console=err, transient=True, disable=as_json) as prog:
            task = prog.add_task("training the default model", total=None)
            model, mpath = default_model(seed=0, progress=lambda done, total: prog.update(task, completed=done,
                                                                                           total=total),
                                         log=lambda m: err.print(m))
        err.print(f"default model {mpath} ({model.sha256[:12]}...): features {', '.join(model.feature_names)}")

    sorter_cfg = SorterConfig(target_shell_recall=target_shell_recall, threshold=threshold, late_policy=late_policy,
                              n_jobs=n_jobs)
    n_blocks = int(-(-seconds * line_cfg.line_rate_hz // line_cfg.block_lines))
    if plc_uri is not None and not simulate:
        raise click.UsageError("--plc runs the whole loop on the simulated line: give it with --simulate")
    from foodvision.plc.loop import plc_actuator

    run_info = {"command": "walnut sort", "model": str(model_path or mpath), "model_sha256": model.sha256,
                "model_signature": model_signature(model)}
    # the inputs are checked: now the outputs (an --audit log is locked, and moved aside under --force)
    audit = _open_audit(Path(audit_path), force, key_path, run_info) if audit_path is not None else None
    run_dir = new_run_dir(Path(out_base))
    camera_line = page = scada = rec = produced = None
    try:
        if simulate and camera_uri is None and render != "inline":
            # the belt's renderer starts first (its own process: it is ahead when the loop starts; or all of it now)
            from foodvision.sorter.simulate import _new_line

            produced = _new_line(line_cfg, int(seed), seconds, render, 32)
        ap = Path(audit_path) if audit_path is not None else run_dir / "audit.jsonl"
        rec = records_observer(db, run_dir, line_id=line_id, lot=lot, product_code=product_code, audit_log=ap,
                               preload=("foodvision.sorter.decision",))
        if camera_uri is not None and simulate:
            from foodvision.acquire.settings import CameraConfigError
            from foodvision.sim.camera_feed import CameraFedLine
            from foodvision.sim.walnut_line import SimulatedLine

            try:
                camera_line = CameraFedLine(SimulatedLine(line_cfg, seed=seed), seconds, camera_uri)
            except (CameraConfigError, ValueError) as exc:
                raise click.UsageError(f"--camera: {exc}") from None
        page = _start_page(web, run_dir, model, model_path or mpath, err)
        scada = start_scada(scada_at, err)
        if audit is None:
            audit = _open_audit(ap, force, key_path, {**run_info, "run_dir": str(run_dir)})
    except BaseException:
        if audit is not None:
            audit.close("error: the run did not start")
        if rec is not None:
            rec.close()
        if produced is not None:
            produced.close()
        if camera_line is not None:
            camera_line.close()
        if page is not None:
            page.stop()
        stop_scada(scada)
        remove_if_empty(run_dir)
        raise
    observers = [o for o in (rec, page and page.observer, scada) if o is not None]
    try:
        with audit, plc_actuator(plc_uri, audit, err) as actuator:
            if rec is not None:
                rec.audit = audit          # the run's audit head goes with its records
            if store is not None:
                from foodvision.sorter.live import sort_stream

                meta = store.meta
                rate = float(meta.get("line_rate_hz") or line_cfg.line_rate_hz)
                summary = sort_stream(store.blocks(line_cfg.block_lines, line_rate_hz=rate), model,
                                      line_cfg.nozzle_bank(), line_rate_hz=rate,
                                      mm_per_px=float(meta.get("mm_per_px") or line_cfg.mm_per_px),
                                      sorter_config=sorter_cfg, audit=audit, observers=observers,
                                      source_summary=store.describe)
            elif camera_uri is not None and not simulate:
                from foodvision.acquire.settings import CameraConfigError
                from foodvision.sorter.live import run_camera

                try:
                    summary = run_camera(camera_uri, model, line_cfg, sorter_cfg, audit, seconds=seconds,
                                         lines_per_frame=lines_per_frame, trigger_source=trigger_source,
                                         settings=cam_entry.settings() if line_file is not None else None,
                                         observers=observers)
                except CameraConfigError as exc:
                    raise click.UsageError(f"--camera {camera_uri}: {exc}") from None
            elif live and not as_json:
                with Dashboard(err) as dash:
                    summary = simulate_sort(seconds, seed, model, line_config=line_cfg, sorter_config=sorter_cfg,
                                            audit=audit, on_block=dash, line=camera_line or produced,
                                            observers=observers, actuator=actuator)
            else:
                from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

                with Progress(TextColumn("{task.description}"), BarColumn(),
                              TextColumn("{task.completed}/{task.total}"), TimeRemainingColumn(),
                              console=err, transient=True, disable=as_json) as prog:
                    task = prog.add_task("sorting (blocks)", total=n_blocks)
                    summary = simulate_sort(seconds, seed, model, line_config=line_cfg, sorter_config=sorter_cfg,
                                            audit=audit, line=camera_line or produced, observers=observers,
                                            actuator=actuator,
                                            progress=lambda done, total: prog.update(task, completed=done,
                                                                                     total=total))
        if camera_line is not None:
            summary["camera"] = camera_line.describe()["camera"]
    finally:
        if camera_line is not None:
            camera_line.close()
        if produced is not None:
            produced.close()
        scada_state = stop_scada(scada)
    if scada_state is not None:
        summary["scada"] = scada_state
    summary["model_signature"] = model_signature(model)
    _finish(summary, ap, run_dir, model_path, as_json, rec, page, web, err)


def _open_audit(path: Path, force: bool, key_path: str | None, run_info: dict):
    """The run's audit log, locked (click errors: in use by another run, exists without --force, no folder)."""
    from foodvision.io.audit import open_audit_log
    from foodvision.io.lock import LockedError
    from foodvision.io.signing import KeyFileError

    try:
        return open_audit_log(path, existing="refuse", force=force, fsync="background",
                              key=key_path or "default", run_info=run_info)
    except (LockedError, FileExistsError, FileNotFoundError, KeyFileError, ValueError) as exc:
        raise click.UsageError(f"--audit: {exc}") from None


def _finish(summary: dict, ap: Path, run_dir: Path, model_path: str | None, as_json: bool, rec, page, web,
            err) -> None:
    from rich.console import Console

    from foodvision.io.atomic import atomic_write_json
    from foodvision.io.audit import verify_audit_log
    from foodvision.sorter.dashboard import accounting_table

    check = verify_audit_log(ap)
    summary["audit_log"] = str(ap)
    summary["audit"] = {"path": str(ap), **check.to_dict()}     # its head: the link to this run's records
    summary["run_dir"] = str(run_dir)
    summary["model"] = str(model_path) if model_path else "default"
    if rec is not None:
        summary["records"] = rec.close()
    atomic_write_json(run_dir / "summary.json", summary)
    finish_live(page, web, echo=err.print)
    if as_json:
        click.echo(json.dumps(summary, default=str, allow_nan=True))
    else:
        out = Console()
        if "shells" in summary:
            out.print(accounting_table(summary))
        else:
            out.print(f"fragments {summary['fragments']} ({summary['fragments_per_s']:.0f}/s), rejected "
                      f"{summary['rejected']}, region rejects {summary['region_rejects']}, late "
                      f"{summary['late_decisions']}; camera {summary.get('source')}")
        out.print(f"audit log: {ap}  (check: foodvision audit verify {ap})")
        out.print(f"summary:   {run_dir / 'summary.json'}")
        if rec is not None:
            out.print(records_line(summary["records"]))
    if not check.ok:
        err.print(f"[red]error:[/red] the audit log {ap} does not verify: line {check.first_bad_line}: {check.reason}")
        sys.exit(1)
    sys.exit(0)


def _start_page(web: dict, run_dir: Path, model, model_file, err):
    """The live page of ``--serve`` (None without it)."""
    from foodvision.web.cli import start_live
    from foodvision.web.server import describe_asset

    if not web.get("serve"):
        return None
    mf = Path(model_file) if model_file else None
    report = mf.with_name(mf.stem + "_report") / "index.html" if mf else None
    assets = {"model": describe_asset(mf, kind="model", sha256=model.sha256, report=report)}
    return start_live(web, run_id=run_dir.name, assets=assets)
