"""``foodvision rig simulate`` and ``foodvision rig calibrate``.

``simulate --out REC --seed N --fillets K [--json]`` runs the twin's
calibration pass (and K fillets for the inspection) into a recording folder and writes
``truth.json`` beside it (``--laser-sheet OFFSET_MM TILT_X TILT_Y`` misaligns
the twin's laser sheet from the beam plane, for the calibration pass and the
fillets alike).  ``calibrate REC --out RIG.json [--json]`` finds the
frames, extracts every feature from the images, calibrates the four CCDs and
the X-ray camera, writes ``RIG.json`` (+ ``RIG.luts.npz``) and the HTML report
(next to RIG.json in ``<stem>_report/`` or in ``--report DIR``).

Without ``--json`` both show a progress bar on stderr (``progress(done, total)`` of the library calls);
what each calibration step found is logged at INFO (``foodvision -v rig calibrate ...``).
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from foodvision._cliparams import FINITE


def _emit(d: dict) -> None:
    from foodvision.io.atomic import json_default
    click.echo(json.dumps(d, indent=2, default=json_default))


class _Bar:
    """A rich progress bar on stderr driven by the ``progress(done, total)`` protocol (a no-op when disabled)."""

    def __init__(self, enabled: bool, description: str) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self._prog = Progress(TextColumn(description), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                              TimeElapsedColumn(), console=Console(stderr=True), disable=not enabled,
                              transient=False)
        self._task = None

    def __enter__(self) -> _Bar:
        self._prog.__enter__()
        self._task = self._prog.add_task("", total=None)
        return self

    def __exit__(self, *exc) -> None:
        self._prog.__exit__(*exc)

    def __call__(self, done: int, total: int | None) -> None:
        self._prog.update(self._task, completed=done, total=total)


@click.command("simulate")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Recording folder to create.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random draw of the twin.")
@click.option("--fillets", type=click.IntRange(min=0), default=0, show_default=True,
              help="Fillets to simulate after the calibration pass (0: the calibration pass alone).")
@click.option("--rig-description", "rig_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Rig description JSON (default: the built-in rig; see docs/rig.md).")
@click.option("--write-rig-description", "write_rig", type=click.Path(dir_okay=False), default=None,
              help="Write the rig description used to this file (a template to edit).")
@click.option("--laser-sheet", "laser_sheet", type=FINITE, nargs=3, default=None,
              metavar="OFFSET_MM TILT_X TILT_Y",
              help="Misalign the twin's laser sheet: Z_w = OFFSET_MM + tan(TILT_Y) X_w + tan(TILT_X) Y_w "
                   "(mm, radians; overrides the rig description's 'laser'; default: the description's, "
                   "the beam plane for the built-in rig).")
@click.option("--force", is_flag=True, help="Replace an existing recording.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON summary; no progress bar.")
def simulate(out: str, seed: int, fillets: int, rig_path: str | None, write_rig: str | None,
             laser_sheet: tuple[float, float, float] | None, force: bool, as_json: bool) -> None:
    """Simulate the calibration pass (and K fillets) of the X-ray + laser rig into a recording."""
    import dataclasses
    import math
    import time

    from foodvision.sim.rig import default_rig, load_rig_description
    from foodvision.sim.twin import simulate_recording

    try:
        rig = load_rig_description(rig_path) if rig_path else default_rig()
        if laser_sheet:
            off, tx, ty = (float(v) for v in laser_sheet)
            if not all(math.isfinite(v) for v in (off, tx, ty)):
                raise ValueError(f"--laser-sheet values must be finite, got {laser_sheet}")
            if abs(tx) > 0.1 or abs(ty) > 0.1 or abs(off) > 20.0:
                raise ValueError(f"--laser-sheet expects a misalignment (|OFFSET_MM| <= 20 mm, |TILT| <= 0.1 rad), "
                                 f"got {off} mm, {tx} rad, {ty} rad: tilts are in radians")
            rig = dataclasses.replace(rig, laser=dataclasses.replace(rig.laser, offset_mm=off, tilt_x=tx,
                                                                     tilt_y=ty))
        if write_rig:
            rig.save(write_rig, overwrite=force)
    except (ValueError, KeyError, TypeError, FileExistsError, FileNotFoundError) as exc:
        raise click.ClickException(str(exc)) from None
    t0 = time.perf_counter()
    with _Bar(not as_json, "simulating") as bar:
        try:
            summary = simulate_recording(out, seed=seed, rig=rig, fillets=fillets, overwrite=force, progress=bar)
        except (FileExistsError, FileNotFoundError, RuntimeError, ValueError) as exc:
            raise click.ClickException(str(exc)) from None
    summary["seconds"] = round(time.perf_counter() - t0, 3)
    summary["truth"] = str(Path(out) / "truth.json")
    if as_json:
        _emit(summary)
    else:
        click.echo(f"recording {summary['recording']}: {summary['n_ticks']} ticks, faces at ticks "
                   f"{summary['face_ticks']['back']:.2f} / {summary['face_ticks']['front']:.2f}, "
                   f"{summary['seconds']:.1f} s; truth in {summary['truth']}")
        ph = summary["xray_photons"]
        click.echo(f"x-ray: {ph['kvp']:g} kV, {ph['tube_current_ma']:g} mA, {ph['line_time_ms']:g} ms per line, "
                   f"{ph['tdi_stages']} TDI stage(s), {ph['source_detector_mm']:g} mm source-detector, "
                   f"{ph['pixel_mm']:g} mm pixels: {ph['absorbed_through_belt']:.0f} photons absorbed per pixel "
                   f"and line through the belt ({ph['equivalent_quanta_through_belt']:.0f} equivalent quanta)")


@click.command("calibrate")
@click.argument("rec", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out", type=click.Path(dir_okay=False), required=True, help="RIG.json to write.")
@click.option("--report", "report_dir", type=click.Path(file_okay=False), default=None,
              help="Folder of the HTML report (default: <RIG stem>_report next to RIG.json).")
@click.option("--force", is_flag=True, help="Replace an existing RIG.json / report.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object (with 'errors').")
def calibrate(rec: str, out: str, report_dir: str | None, force: bool, as_json: bool) -> None:
    """Calibrate the four CCDs and the X-ray camera from a recorded calibration pass."""
    from foodvision.io.recording import MissingFrameError, RecordingFormatError
    from foodvision.io.sources import open_source
    from foodvision.rig.calibrate import RigCalibrationError, calibrate_rig
    from foodvision.rig.dots import DotMatchError
    from foodvision.rig.report import write_report
    from foodvision.rig.xray_features import FaceDetectionError, PinShadowError

    outp = Path(out)
    if outp.exists() and not force:
        raise click.ClickException(f"'{outp}' exists: pass --force to replace it, or choose another --out")
    rep_dir = Path(report_dir) if report_dir else outp.with_name(outp.stem + "_report")
    if (rep_dir / "index.html").exists() and not force:
        raise click.ClickException(f"report '{rep_dir}' exists: pass --force to replace it, or use --report DIR")
    try:
        src = open_source(rec)
        with _Bar(not as_json, "calibrating") as bar:
            cal = calibrate_rig(src, progress=bar)
        path = cal.save(outp, overwrite=force)
        page = write_report(cal, src, rep_dir, overwrite=True)
    except (MissingFrameError, RecordingFormatError, RigCalibrationError, DotMatchError, FaceDetectionError,
            PinShadowError, FileExistsError, FileNotFoundError, KeyError) as exc:
        raise click.ClickException(str(exc)) from None
    d = {"rig": str(path), "report": str(page), "errors": cal.errors, "frames": cal.frames,
         "faces": {"back_tick": cal.faces.back, "front_tick": cal.faces.front},
         "outliers": [x for r in cal.ccd.values() for x in r.dropped] + cal.xray_dropped,
         "combined_by_camera": cal.combined_by_camera, "coplanarity": cal.coplanarity,
         "laser_sheet": cal.laser_sheet(), "frame_offset_mm": cal.frame_offset_mm,
         "mapping_uncertainty": cal.uncertainty,
         "seconds": round(cal.seconds, 3)}
    if as_json:
        _emit(d)
        return
    from rich.console import Console

    from foodvision.rig._demo import print_tables
    print_tables(Console(), cal.errors, cal.combined_by_camera)
    click.echo(f"rig: {path}\nreport: {page}")



def _design_table(d: dict) -> list[str]:
    def f(v):
        return "  -  " if v is None else f"{v:.3f}"

    lines = [f"dose budget: {d['kvp']:g} kV, {d['fillets']} products (seed {d['seed']}), bone >= 2 mm recall: "
             "detector / ideal observer",
             f"{'mA':>6} {'photons':>8} {'eq.quanta':>9} {'TDI eq.':>7} {'belt m/s':>8} | {'all':^13} | "
             f"{'calcified':^13} | {'partial':^13} | {'elongated':^13} | {'FP':>5}"]
    for lv in d["levels"]:
        r, i = lv["recall_ge_2mm"], lv["ideal_recall_ge_2mm"]
        cells = " | ".join(f"{f(r[k])} / {f(i[k])}" for k in ("all", "calcified", "partial", "elongated"))
        fp = lv["false_positive_fillets"]
        lines.append(f"{lv['tube_current_ma']:>6g} {lv['photons_per_pixel_line']:>8.0f} "
                     f"{lv['equivalent_quanta']:>9.0f} {lv['tdi_stages_equivalent']:>7.2f} "
                     f"{lv['belt_speed_m_s_equivalent']:>8.3f} | {cells} | "
                     f"{'  -' if fp is None else f'{fp:.3f}':>5}")
    reach = d["reaches_0_99"]
    lines.append("reaches 0.99 at <= 3 % false positives: " + (
        f"{reach['tube_current_ma']:g} mA ({reach['photons_per_pixel_line']:.0f} photons per pixel and line)"
        if reach else "no level tested"))
    return lines


@click.command("design")
@click.option("--fillets", type=click.IntRange(min=1), default=6, show_default=True,
              help="Products of the study pass (the default product mix, half of them contaminated, bone-heavy).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the layout (noise: seed + 1 + level).")
@click.option("--tube-currents", "currents", type=str, default=None, metavar="MA[,MA...]",
              help="Tube currents of the dose levels (mA; default 0.25x, 0.5x, 1x, 2x, 4x the rig's).")
@click.option("--rig-description", "rig_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Rig description JSON (default: the built-in rig).")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Folder for the report: index.html (table and dose curve), dose.png, design.json.")
@click.option("--force", is_flag=True, help="Replace an existing report in --out.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object; no progress bar.")
def design(fillets: int, seed: int, currents: str | None, rig_path: str | None, out: str | None, force: bool,
           as_json: bool) -> None:
    """Dose budget: bone >= 2 mm recall and false positives against photons per pixel and line."""
    from foodvision.sim.poultry.study import dose_design, write_design_report
    from foodvision.sim.rig import default_rig, load_rig_description

    if out and (Path(out) / "index.html").exists() and not force:
        raise click.ClickException(f"'{Path(out) / 'index.html'}' exists: pass --force to replace it, "
                                   "or choose another --out")
    try:
        rig = load_rig_description(rig_path) if rig_path else default_rig()
        cur = None
        if currents:
            try:
                cur = [float(v) for v in currents.split(",") if v.strip()]
            except ValueError:
                raise ValueError(f"--tube-currents must be numbers separated by commas (mA), got {currents!r}") \
                    from None
        with _Bar(not as_json, "dose levels") as bar:
            d = dose_design(rig, n_fillets=fillets, seed=seed, currents_ma=cur, progress=bar)
    except (ValueError, KeyError, TypeError, FileNotFoundError) as exc:
        raise click.ClickException(str(exc)) from None
    if out:
        d["report"] = str(write_design_report(d, out, _design_table(d), overwrite=force))
    if as_json:
        _emit(d)
    else:
        click.echo("\n".join(_design_table(d)))
        if out:
            click.echo(f"report: {d['report']}")
