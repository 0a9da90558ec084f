"""``foodvision calib``: calibrate one camera from point correspondences.

``foodvision calib tsai POINTS --ncx N --nfx N --dx MM --dy MM --cx PX --cy PX [--json]``
    POINTS: one point a line ``xw yw zw Xf Yf`` (Willson's format; mm, px).
``foodvision calib linescan POINTS [--pixel-mm MM] [--json]``
    POINTS: one pin a line ``Xw Yw u`` (mm, mm, detector px).
``foodvision calib export CAL.json --to opencv|ros|halcon|json|yaml [--out FILE] [--json]``
    A calibration file (or the cameras of a ``RIG.json``) in another tool's
    format (:mod:`foodvision.camera.interop`).
``foodvision calib import FILE --from opencv --dx MM --dy MM --out CAL.json``
    An OpenCV calibration as a foodvision calibration file.

Lines starting with ``#`` and blank lines are ignored.  ``--out FILE`` also
saves the calibration file (:mod:`foodvision.io.calibration`); an existing
file is kept unless ``--force``.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import click
import numpy as np

from foodvision._cliparams import FINITE, POSITIVE

__all__ = ["calib", "read_points", "errors_table"]


def read_points(path: str | Path, ncols: int, what: str) -> np.ndarray:
    """Read a whitespace-separated point file with ``ncols`` numbers a line.

    Raises ``click.ClickException`` naming the file, line and problem.
    """
    path = Path(path)
    rows = []
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise click.ClickException(f"cannot read {what} file '{path}': {exc}") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != ncols:
            raise click.ClickException(f"{path}:{lineno}: expected {ncols} numbers ({what}), got {len(parts)}: "
                                       f"{line.strip()!r}")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise click.ClickException(f"{path}:{lineno}: not a number in {line.strip()!r}") from None
        if not all(np.isfinite(vals)):
            raise click.ClickException(f"{path}:{lineno}: NaN or inf in {line.strip()!r}")
        rows.append(vals)
    if not rows:
        raise click.ClickException(f"{path}: no points found (expected one {what} a line)")
    return np.array(rows, dtype=np.float64)


def _emit_json(d: dict) -> None:
    from foodvision.io.jsonfile import to_jsonable
    click.echo(json.dumps(to_jsonable(d), indent=2, allow_nan=False))


def errors_table(title: str, errors: dict, digits: int = 4):
    """A rich table of :func:`~foodvision.camera.error_statistics` (tables 4.1-4.3 layout).

    Parameters
    ----------
    title : str
    errors : dict
        ``{"px": {"mean", "rms", "std", "max"}, "mm": {...}}``.
    digits : int
        Decimals printed.
    """
    from rich.table import Table
    t = Table(title=title)
    t.add_column("Unit")
    for k in ("MEAN", "RMS", "STD", "MAX"):
        t.add_column(k, justify="right")
    for unit, label in (("px", "Pixel"), ("mm", "mm")):
        e = errors[unit]
        t.add_row(label, *(f"{e[k]:.{digits}f}" for k in ("mean", "rms", "std", "max")))
    return t


def _save_and_describe(result, points: str, out: str | None, name: str | None, force: bool) -> dict:
    """Save ``result`` to ``--out`` (never over an existing file unless ``--force``); its ``--json`` dict."""
    saved = None
    if out is not None:
        from foodvision.io.calibration import save_calibration
        extra = {"points_file": str(points)}
        sel = getattr(result, "model_selection", None)
        if sel is not None:
            extra["model_selection"] = {k: sel[k] for k in ("chosen", "fixed", "reason")}
        try:
            saved = str(save_calibration(out, result, name=name, extra=extra, overwrite=force))
        except (FileExistsError, FileNotFoundError) as exc:
            raise click.ClickException(str(exc)) from None
    d = result.to_dict()
    d["points_file"] = str(points)
    d["saved"] = saved
    return d


def _print_parameters(title: str, rows, std: dict, extra_rows=()) -> None:
    """Print the parameter table (value and std; angles converted to degrees), then the extra rows."""
    from rich.console import Console
    from rich.table import Table
    t = Table(title=title)
    for c in ("parameter", "value", "std", "unit"):
        t.add_column(c, justify="left" if c in ("parameter", "unit") else "right")
    for label, v, key, unit in rows:
        s = std[key] * (180 / np.pi if unit == "deg" else 1.0)
        t.add_row(label, f"{v:.6g}", f"{s:.3g}", unit)
    for row in extra_rows:
        t.add_row(*row)
    Console().print(t)


def _print_footer(result, saved: str | None, lines=()) -> None:
    from rich.console import Console
    con = Console()
    for line in lines:
        con.print(line)
    for w in result.warnings:
        con.print(f"[yellow]warning:[/] {w}")
    if saved:
        con.print(f"saved {saved}")


@click.group("calib")
def calib() -> None:
    """Calibrate a CCD (Tsai) or the X-ray line-scan camera from point correspondences."""


@calib.command("tsai")
@click.argument("points", type=click.Path(exists=True, dir_okay=False))
@click.option("--ncx", type=POSITIVE, default=None, help="Sensor elements in x (Tsai's Ncx).")
@click.option("--nfx", type=POSITIVE, default=None, help="Pixels in a frame-grabber line (Tsai's Nfx).")
@click.option("--dx", type=POSITIVE, default=None, help="Sensor element pitch in x, mm.")
@click.option("--dy", type=POSITIVE, default=None, help="Sensor element pitch in y, mm.")
@click.option("--cx", type=FINITE, default=None, help="Initial principal point column, px.")
@click.option("--cy", type=FINITE, default=None, help="Initial principal point row, px.")
@click.option("--sx", type=POSITIVE, default=None, help="Horizontal scale factor (kept fixed)  [default: 1.0]")
@click.option("--start", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A Tsai calibration file (e.g. from 'calib import') giving the sensor constants and the initial "
                   "principal point; options given on the command line win.")
@click.option("--objective", type=click.Choice(["pixel", "tsai"]), default="pixel", show_default=True,
              help="Final objective: pixel re-projection error (ML) or the text's eq. 4.20.")
@click.option("--model", "model", type=click.Choice(["auto", "full", "fixed-centre", "no-distortion",
                                                     "fixed-centre-no-distortion"]), default="auto",
              show_default=True, help="Tsai model: 'auto' chooses by predicted out-of-sample error between the full "
                                      "model and ones with cx, cy held at --cx/--cy and/or kappa1 = 0.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of tables.")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Also save the calibration file here.")
@click.option("--name", default=None, help="Camera name stored in the calibration file (e.g. A1).")
@click.option("--force", is_flag=True, help="Overwrite an existing --out file.")
def tsai_cmd(points, ncx, nfx, dx, dy, cx, cy, sx, start, objective, model, as_json, out, name, force) -> None:
    """Tsai coplanar calibration from POINTS (one 'xw yw zw Xf Yf' a line)."""
    given = {"ncx": ncx, "nfx": nfx, "dx": dx, "dy": dy, "cx": cx, "cy": cy, "sx": sx}
    if start is not None:
        from foodvision.io.calibration import CalibrationFileError, load_calibration
        try:
            rec = load_calibration(start)
        except (CalibrationFileError, FileNotFoundError) as exc:
            raise click.ClickException(str(exc)) from None
        if rec.kind != "tsai":
            raise click.ClickException(f"--start '{start}' is a {rec.kind} calibration; give a Tsai (CCD) one")
        base = {**rec.camera.sensor.to_dict(), "cx": rec.camera.cx, "cy": rec.camera.cy}
        given = {k: base[k] if v is None else v for k, v in given.items()}
    if given["sx"] is None:
        given["sx"] = 1.0
    missing = [f"--{k}" for k, v in given.items() if v is None]
    if missing:
        raise click.UsageError(f"missing option(s) {', '.join(missing)}: give them, or --start CAL.json with a Tsai "
                               "calibration that holds them")
    ncx, nfx, dx, dy, cx, cy, sx = (given[k] for k in ("ncx", "nfx", "dx", "dy", "cx", "cy", "sx"))
    from foodvision.camera import (
        TSAI_MODELS,
        CalibrationError,
        CalibrationWarning,
        SensorConstants,
        calibrate_tsai,
        select_tsai_model,
    )
    data = read_points(points, 5, "'xw yw zw Xf Yf' point")
    try:
        sensor = SensorConstants(dx=dx, dy=dy, ncx=ncx, nfx=nfx, sx=sx)
        with warnings.catch_warnings():  # printed below (and in --json "warnings")
            warnings.simplefilter("ignore", CalibrationWarning)
            if model == "auto":
                result = select_tsai_model(data[:, :3], data[:, 3:], sensor, cx, cy, objective=objective)
            else:
                result = calibrate_tsai(data[:, :3], data[:, 3:], sensor, cx, cy, objective=objective,
                                        fixed=TSAI_MODELS[model])
    except (CalibrationError, ValueError, TypeError) as exc:
        raise click.ClickException(str(exc)) from None
    d = _save_and_describe(result, points, out, name, force)
    if as_json:
        _emit_json(d)
        return
    cam = result.camera
    rx, ry, rz = cam.euler
    rows = [("f", cam.f, "f", "mm"), ("kappa1", cam.kappa1, "kappa1", "1/mm^2"),
            ("Rx", np.degrees(rx), "Rx", "deg"), ("Ry", np.degrees(ry), "Ry", "deg"),
            ("Rz", np.degrees(rz), "Rz", "deg"), ("Tx", cam.T[0], "Tx", "mm"), ("Ty", cam.T[1], "Ty", "mm"),
            ("Tz", cam.T[2], "Tz", "mm"), ("cx", cam.cx, "cx", "px"), ("cy", cam.cy, "cy", "px")]
    _print_parameters(f"Tsai calibration of {points} ({result.n_points} points, objective: {objective})", rows,
                      result.std, [("Tz/f", f"{cam.T[2] / cam.f:.5g}", "", "")])
    alt = result.alternatives["tsai" if objective == "pixel" else "pixel"]
    other = "eq. 4.20 (tsai)" if objective == "pixel" else "pixel"
    lines = [errors_table("Error statistics (extracted vs re-projected, table 4.1 style)", result.errors),
             f"other objective ({other}): pixel RMS {alt['errors']['px']['rms']:.4f} px"]
    if result.model_selection is not None:
        lines.append(f"model: {result.model_selection['chosen']} -- {result.model_selection['reason']}")
    elif result.fixed:
        lines.append(f"model: {model} ({', '.join(result.fixed)} fixed)")
    _print_footer(result, d["saved"], lines)


@calib.command("linescan")
@click.argument("points", type=click.Path(exists=True, dir_okay=False))
@click.option("--pixel-mm", type=POSITIVE, default=0.4, show_default=True, help="Detector pitch, mm per pixel.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of tables.")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Also save the calibration file here.")
@click.option("--name", default="xray", show_default=True, help="Camera name stored in the calibration file.")
@click.option("--force", is_flag=True, help="Overwrite an existing --out file.")
def linescan_cmd(points, pixel_mm, as_json, out, name, force) -> None:
    """X-ray line-scan calibration from POINTS (one 'Xw Yw u' a line)."""
    from foodvision.camera import CalibrationError, CalibrationWarning, calibrate_linescan
    data = read_points(points, 3, "'Xw Yw u' pin")
    try:
        with warnings.catch_warnings():  # printed below (and in --json "warnings")
            warnings.simplefilter("ignore", CalibrationWarning)
            result = calibrate_linescan(data[:, :2], data[:, 2], pixel_mm=pixel_mm)
    except (CalibrationError, ValueError, TypeError) as exc:
        raise click.ClickException(str(exc)) from None
    d = _save_and_describe(result, points, out, name, force)
    if as_json:
        _emit_json(d)
        return
    cam = result.camera
    rows = (("f'", cam.f, "f", "px"), ("u0'", cam.u0, "u0", "px"), ("theta", np.degrees(cam.theta), "theta", "deg"),
            ("tx", cam.tx, "tx", "mm"), ("ty", cam.ty, "ty", "mm"),
            ("source X", cam.source_xy[0], "source_x", "mm"), ("source Y", cam.source_xy[1], "source_y", "mm"))
    _print_parameters(f"X-ray line-scan calibration of {points} ({result.n_points} pins)", rows, result.std,
                      [("source-detector", f"{cam.source_detector_mm:.5g}", "", "mm")])
    _print_footer(result, d["saved"], [errors_table("Error statistics (table 4.2 style)", result.errors)])


# ============================================================================= export / import

_EXT = {"opencv": ".yml", "ros": ".yaml", "halcon": ".dat", "json": ".json", "yaml": ".yaml"}


def _parse_size(size: str | None) -> tuple[int, int] | None:
    if size is None:
        return None
    try:
        w, h = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT in pixels (e.g. 640x480), got {size!r}",
                                 param_hint="--size") from None
    return w, h


def _load_cameras(path: str, size: tuple[int, int] | None) -> tuple[dict, list[str]]:
    """{name: (camera, image_size or n_pixels, how the size was found)} of a calibration file or RIG.json."""
    from foodvision.camera import LineScanCamera, TsaiCamera
    from foodvision.io.calibration import CalibrationFileError, calibration_from_dict
    from foodvision.io.jsonfile import read_json
    try:
        d = read_json(path, "calibration file")
    except (FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    notes: list[str] = []
    out: dict = {}
    if isinstance(d, dict) and d.get("format") == "foodvision.calibration":
        try:
            rec = calibration_from_dict(d, source=path)
        except CalibrationFileError as exc:
            raise click.ClickException(str(exc)) from None
        name = rec.name or Path(path).stem
        if rec.kind == "linescan":
            out[name] = (rec.camera, rec.extra.get("n_pixels"))
        else:
            sz = size or (tuple(rec.extra["image_size"]) if "image_size" in rec.extra else None)
            if sz is None:
                sz = (int(round(rec.camera.sensor.nfx)), int(round(2 * rec.camera.cy + 1)))
                notes.append(f"{name}: the file holds no image size; assumed {sz[0]} x {sz[1]} px (Nfx by "
                             "2 cy + 1): give --size WxH for the real frame")
            out[name] = (rec.camera, sz)
        return out, notes
    if isinstance(d, dict) and "ccd" in d and "xray" in d:
        try:
            for n, c in d["ccd"].items():
                sz = size or (int(c["width"]), int(c["height"]))
                out[n] = (TsaiCamera.from_dict(c), sz)
            out["xray"] = (LineScanCamera.from_dict(d["xray"]), d["xray"].get("n_pixels"))
        except (KeyError, ValueError, TypeError) as exc:
            raise click.ClickException(f"'{path}': not a valid rig calibration: {exc}") from None
        return out, notes
    raise click.ClickException(f"'{path}' is neither a foodvision calibration file (format "
                               "'foodvision.calibration') nor a rig calibration (RIG.json with 'ccd' and 'xray')")


def _export_texts(name: str, cam, size, fmt: str) -> tuple[dict[str, str], dict]:
    """{suffix: text} of one camera in ``fmt`` and its fit summary."""
    import yaml

    from foodvision.camera import interop
    if fmt == "opencv":
        fit = interop.opencv_intrinsics(cam, size)
        return {"": interop.opencv_yaml(cam, size, name=name)}, {"fit_max_px": fit.fit_max_px,
                                                                   "fit_rms_px": fit.fit_rms_px}
    if fmt == "ros":
        fit = interop.opencv_intrinsics(cam, size)
        return {"": interop.ros_camera_info_yaml(cam, size, name=name)}, {"fit_max_px": fit.fit_max_px,
                                                                           "fit_rms_px": fit.fit_rms_px}
    if fmt == "halcon":
        h = interop.halcon_division(cam, size)
        return ({"": interop.halcon_cam_par_text(cam, size), ".pose": interop.halcon_pose_text(cam)},
                {"fit_max_px": h["fit_max_px"], "fit_rms_px": h["fit_rms_px"], "kappa": h["kappa"]})
    desc = interop.linescan_description(cam, n_pixels=size, name=name)
    text = json.dumps(desc, indent=2) + "\n" if fmt == "json" else yaml.safe_dump(desc, sort_keys=False)
    return {"": text}, {}


@calib.command("export")
@click.argument("calibration", type=click.Path(exists=True, dir_okay=False))
@click.option("--to", "fmt", type=click.Choice(["opencv", "ros", "halcon", "json", "yaml"]), required=True,
              help="opencv / ros / halcon for CCD (Tsai) cameras; json / yaml for the X-ray line-scan camera.")
@click.option("--out", type=click.Path(), default=None,
              help="Output file (one camera) or folder (several, one file each); default: print to stdout.")
@click.option("--camera", "cameras", multiple=True, help="Of a RIG.json: export only these (A1 ... B2, xray).")
@click.option("--size", default=None, help="Image size WIDTHxHEIGHT, px (CCD calibration files hold none).")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary (files, fit errors) instead.")
@click.option("--force", is_flag=True, help="Overwrite existing output files.")
def export_cmd(calibration, fmt, out, cameras, size, as_json, force) -> None:
    """Write CALIBRATION (a calibration file or RIG.json) in another tool's format."""
    from foodvision.camera import LineScanCamera, TsaiCamera
    from foodvision.io.atomic import atomic_write_text
    found, notes = _load_cameras(calibration, _parse_size(size))
    want = LineScanCamera if fmt in ("json", "yaml") else TsaiCamera
    if cameras:
        unknown = [c for c in cameras if c not in found]
        if unknown:
            raise click.ClickException(f"--camera {unknown}: '{calibration}' has cameras {sorted(found)}")
        found = {n: found[n] for n in cameras}
    sel = {n: v for n, v in found.items() if isinstance(v[0], want)}
    if not sel:
        kinds = "CCD (Tsai)" if want is TsaiCamera else "X-ray line-scan"
        raise click.ClickException(f"--to {fmt} exports {kinds} cameras; '{calibration}' has none among "
                                   f"{sorted(found)} (opencv/ros/halcon: CCD cameras; json/yaml: the X-ray camera)")
    many = len(sel) > 1
    if many and out is None and not as_json:
        raise click.UsageError(f"{len(sel)} cameras to export ({', '.join(sel)}): give --out FOLDER (or --camera)")
    if many and out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    summary = {"format": fmt, "source": str(calibration), "notes": notes, "cameras": {}}
    for n, (cam, sz) in sel.items():
        try:
            texts, fit = _export_texts(n, cam, sz, fmt)
        except (ValueError, TypeError) as exc:
            raise click.ClickException(f"{n}: {exc}") from None
        entry = {**fit, "image_size": list(sz) if isinstance(sz, tuple) else sz, "files": []}
        for suffix, text in texts.items():
            if out is None:
                if not as_json:
                    click.echo(text, nl=False)
                entry.setdefault("text", {})[suffix or "main"] = text
                continue
            dest = Path(out) / f"{n}{suffix}{_EXT[fmt]}" if many else (
                Path(out) if not suffix else Path(out).with_name(Path(out).stem + suffix + Path(out).suffix))
            try:
                atomic_write_text(dest, text, overwrite=force)
            except (FileExistsError, FileNotFoundError) as exc:
                raise click.ClickException(str(exc)) from None
            entry["files"].append(str(dest))
        summary["cameras"][n] = entry
    if as_json:
        _emit_json(summary)
        return
    if out is not None:
        from rich.console import Console
        con = Console()
        for n, e in summary["cameras"].items():
            fit = (f"  fit max {e['fit_max_px']:.4g} px, RMS {e['fit_rms_px']:.4g} px" if "fit_max_px" in e else "")
            con.print(f"{n}: {', '.join(e['files'])}{fit}")
        for note in notes:
            con.print(f"[yellow]note:[/] {note}")


@calib.command("import")
@click.argument("file", type=click.Path(exists=True, dir_okay=False))
@click.option("--from", "src", type=click.Choice(["opencv"]), required=True, help="Format of FILE.")
@click.option("--dx", type=POSITIVE, required=True, help="Sensor element pitch in x, mm (sets the scale of f).")
@click.option("--dy", type=POSITIVE, required=True, help="Sensor element pitch in y, mm.")
@click.option("--ncx", type=POSITIVE, default=None, help="Sensor elements in x (default: the image width).")
@click.option("--nfx", type=POSITIVE, default=None, help="Pixels in a frame-grabber line (default: the image width).")
@click.option("--size", default=None, help="Image size WIDTHxHEIGHT, px, if FILE holds none.")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="The foodvision calibration file.")
@click.option("--name", default=None, help="Camera name stored in the file.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary.")
@click.option("--force", is_flag=True, help="Overwrite an existing --out file.")
def import_cmd(file, src, dx, dy, ncx, nfx, size, out, name, as_json, force) -> None:
    """Read an OpenCV calibration FILE as a Tsai calibration file (a start for 'calib tsai --start' or LUTs)."""
    from foodvision.camera import SensorConstants, interop
    from foodvision.io.calibration import save_calibration
    try:
        ocv = interop.read_opencv(file)
    except (FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    sz = _parse_size(size) or ocv["image_size"]
    if sz is None:
        raise click.UsageError(f"'{file}' holds no image_width / image_height: give --size WxH")
    if ocv["rvec"] is None or ocv["tvec"] is None:
        raise click.ClickException(f"'{file}' holds no rvec / tvec (the target's pose): a Tsai camera needs them; "
                                   "add the pose of the calibration target, e.g. from cv2.solvePnP, as 'rvec' and "
                                   "'tvec' (mm)")
    try:
        sensor = SensorConstants(dx=dx, dy=dy, ncx=ncx or sz[0], nfx=nfx or sz[0])
        cam, fit = interop.tsai_from_opencv(ocv["camera_matrix"], ocv["distortion"], sz, sensor, ocv["rvec"],
                                            ocv["tvec"])
        saved = save_calibration(out, cam, name=name, overwrite=force,
                                 extra={"imported_from": src, "source_file": str(file), "image_size": list(sz),
                                        "distortion_fit_max_px": fit["fit_max_px"],
                                        "distortion_fit_rms_px": fit["fit_rms_px"]})
    except (ValueError, TypeError, FileExistsError, FileNotFoundError) as exc:
        raise click.ClickException(str(exc)) from None
    d = {"saved": str(saved), "camera": cam.to_dict(), "image_size": list(sz), **fit}
    if as_json:
        _emit_json(d)
        return
    click.echo(f"saved {saved}: f {cam.f:.6g} mm, kappa1 {cam.kappa1:.6g} 1/mm^2, cx {cam.cx:.6g}, cy {cam.cy:.6g} px; "
               f"Tsai's one-term distortion matches OpenCV's to max {fit['fit_max_px']:.4g} px, RMS "
               f"{fit['fit_rms_px']:.4g} px over the {sz[0]} x {sz[1]} frame")
