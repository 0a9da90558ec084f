"""``foodvision rig inspect``: thickness-compensated contaminant detection on a recorded fillet pass."""

from __future__ import annotations

import json
import sys

import click

from foodvision._cliparams import POSITIVE, RATE
from foodvision.io.audit import AuditVerificationError
from foodvision.io.cli import key_option
from foodvision.io.lock import LockedError
from foodvision.plc.cli import plc_option, scada_option, start_scada, stop_scada
from foodvision.records.options import db_options, records_line, records_observer
from foodvision.web.cli import finish_live, serve_options

__all__ = ["inspect", "inspection_options"]


def _table(console, s: dict) -> None:
    from rich.table import Table

    from foodvision.xray.report import detection_rows

    if s.get("detection"):
        for title, det, fp in (("compensated", s["detection"], s["false_positive_fillets"]),
                               ("baseline (uncompensated)", s["baseline_uncompensated"]["detection"],
                                s["baseline_uncompensated"]["false_positive_fillets"])):
            if det is None:  # --no-baseline
                continue
            t = Table(title=f"{title}: false-positive fillets {fp:.3f}")
            for h in ("category", "size mm", "n", "detected", "recall"):
                t.add_column(h, justify="right")
            for r in detection_rows(det):
                t.add_row(r[0], r[1], str(r[2]), str(r[3]), "-" if r[4] != r[4] else f"{r[4]:.3f}")
            console.print(t)
        for cat, d in s["detection"].items():
            if d["recall_ge_2mm"] is not None:
                kinds = d.get("by_kind", {})
                extra = "; ".join(f"{k} {v['detected_ge_2mm']}/{v['n_ge_2mm']}" for k, v in kinds.items()
                                  if len(kinds) > 1 and v["n_ge_2mm"])
                console.print(f"{cat}: recall >= 2 mm {d['recall_ge_2mm']:.3f}" + (f" ({extra})" if extra else ""))
    console.print(f"fillets {s['fillets']}, products {s['products']}, rejected {s['rejected']}, bad ticks "
                  f"{s['bad_ticks']}")
    console.print(f"realtime factor {s['realtime_factor']} at {s['belt_speed_m_s']} m/s "
                  f"(max belt speed {s['max_belt_speed_m_s']} m/s); audit log ok: {s['audit']['ok']}")
    if s.get("report"):
        console.print(f"report: {s['report']}")


def inspection_options(f):
    """The options of one inspection run, shared by ``rig inspect`` and ``archive inspect``:
    ``--segment``, ``--belt-speed``, ``--false-alarm-rate``, ``--min-size``, ``--no-report``,
    ``--no-rig-check``, ``--force``, ``--json``."""
    opts = [
        click.option("--segment", default=None, help="Profiles segment to inspect (default: the first)."),
        click.option("--belt-speed", "belt_speed", type=POSITIVE, default=0.42, show_default=True,
                     help="Line speed (m/s) for the real-time factor."),
        click.option("--false-alarm-rate", type=RATE, default=1e-2, show_default=True,
                     help="Nominal rate of noise-only detections per product (sets the threshold)."),
        click.option("--min-size", "min_size", type=int, default=3, show_default=True,
                     help="Smallest detection (pixels)."),
        click.option("--no-report", is_flag=True, help="Skip the HTML report(s)."),
        click.option("--no-rig-check", "no_rig_check", is_flag=True,
                     help="Inspect even if the rig file does not fit the recording (cameras, sensors, stripe "
                          "rows on empty belt; see docs/reliability.md)."),
        click.option("--force", is_flag=True, help="Replace existing results in --out."),
        click.option("--json", "as_json", is_flag=True, help="Print one JSON object (no progress bar)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


@click.command("inspect")
@click.argument("recording", type=click.Path(exists=True, file_okay=False))
@click.option("--rig", "rig_json", required=True, type=click.Path(exists=True, dir_okay=False),
              help="Calibrated rig (RIG.json of 'rig calibrate'; truth.json has the same schema).")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Output folder (audit log, crops, report); default RECORDING-inspection.")
@inspection_options
@click.option("--baseline/--no-baseline", default=True, show_default=True,
              help="Also run the X-ray-only baseline on every product (a comparison; not in the decision).")
@db_options
@plc_option
@click.option("--simulate", "simulate_plc", is_flag=True,
              help="With --plc: serve a PLC simulator at URI in this process, its encoder driven by the recording.")
@scada_option
@click.option("--camera", "cameras", multiple=True, metavar="ROLE=URI",
              help="Take the ticks from the rig's devices, one per role (xray, A1, A2, B1, B2; repeat the option), "
                   "or 'emulator' for all five on pylon's emulator: RECORDING's fillet pass is then served by the "
                   "emulated devices (docs/camera-stack.md).")
@click.option("--line-config", "line_config_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Line configuration file (TOML): the devices of the roles ([cameras.xray], [cameras.A1]...).")
@serve_options
@key_option
def inspect(recording, rig_json, out, segment, belt_speed, false_alarm_rate, min_size, no_report, force, as_json,
            no_rig_check=False, baseline=True, db=None, line_id=None, lot=None, product_code=None, plc_uri=None,
            simulate_plc=False, scada_at=None, cameras=(), line_config_path=None, key_path=None, **web):
    """Detect bone fragments and foreign bodies in the fillet pass of RECORDING (a recording folder or a
    rig shift store of 'foodvision record --simulate rig')."""
    import contextlib
    from pathlib import Path

    from rich.console import Console
    from rich.progress import Progress
    from threadpoolctl import threadpool_limits

    from foodvision.xray.pipeline import InspectorConfig
    from foodvision.xray.run import inspect_recording

    err = Console(stderr=True)
    if not Path(recording).name:  # '.', '..': name the default output after the folder itself
        recording = str(Path(recording).resolve())
    cam_ctx = contextlib.nullcontext(None)
    if cameras or line_config_path:
        from foodvision.acquire.rig import camera_roles, camera_source
        from foodvision.acquire.settings import CameraConfigError
        from foodvision.io.lineconfig import LineConfigError, load_line_config

        try:
            lf = load_line_config(line_config_path) if line_config_path else None
            cam_ctx = camera_source(recording, camera_roles(cameras, lf))
        except (LineConfigError, CameraConfigError, ValueError) as exc:
            raise click.BadParameter(str(exc), param_hint="--camera") from None
    cfg = InspectorConfig(false_alarm_rate=false_alarm_rate, min_size_px=min_size, save_crops="all",
                          baseline=baseline)

    from foodvision.plc.loop import plc_observer

    rec = records_observer(db, Path(out) if out else Path(recording).with_name(Path(recording).name + "-inspection"),
                           line_id=line_id, lot=lot, product_code=product_code, calibration_file=rig_json)
    page = _start_page(web, recording, rig_json, out, err)
    scada = start_scada(scada_at, err)
    try:
        with threadpool_limits(1), plc_observer(plc_uri, simulate_plc, recording, out, belt_speed) as plc_obs, \
                cam_ctx as cam_src:
            obs = [o for o in (rec, plc_obs, page and page.observer, scada) if o is not None] or None
            if as_json:
                s = inspect_recording(recording, rig_json, out, config=cfg, belt_speed_m_s=belt_speed,
                                      segment=segment, force=force, report=not no_report, observers=obs,
                                      source=cam_src, rig_check=not no_rig_check, key=key_path or "default")
            else:
                with Progress(console=err, transient=True) as prog:
                    task = prog.add_task("inspecting", total=None)

                    def cb(done, total):
                        prog.update(task, completed=done, total=total)

                    s = inspect_recording(recording, rig_json, out, config=cfg, belt_speed_m_s=belt_speed,
                                          segment=segment, force=force, progress=cb, report=not no_report,
                                          observers=obs, source=cam_src, rig_check=not no_rig_check,
                                          key=key_path or "default")
            if plc_obs is not None:
                s["plc"] = plc_obs.summary()
            if cam_src is not None:
                s["cameras"] = cam_src.summary()
    except (FileExistsError, FileNotFoundError, ValueError, KeyError, LockedError, AuditVerificationError) as exc:
        err.print(f"[red]error:[/red] {exc}")
        if rec is not None:
            rec.close()
        if page is not None:
            page.stop()
        stop_scada(scada)
        sys.exit(1 if isinstance(exc, AuditVerificationError) else 2)
    if rec is not None:
        s["records"] = rec.close()
    if scada is not None:
        s["scada"] = stop_scada(scada)
    finish_live(page, web, echo=err.print)
    if as_json:
        click.echo(json.dumps(s, default=float))
    else:
        _table(Console(), s)
        if rec is not None:
            Console().print(records_line(s["records"]))


def _start_page(web: dict, recording, rig_json, out, err):
    """The live page of ``--serve`` (None without it)."""
    from pathlib import Path

    from foodvision.web.cli import start_live
    from foodvision.web.server import describe_asset

    if not web.get("serve"):
        return None
    rj = Path(rig_json)
    assets = {"calibration": describe_asset(rj, kind="calibration", report=rj.with_name(rj.stem + "_report") /
                                            "index.html")}
    rec = Path(recording)
    run_id = Path(out).name if out else rec.name + "-inspection"
    return start_live(web, run_id=run_id, assets=assets)
