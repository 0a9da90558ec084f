"""``foodvision calib``: calibrate one camera from point correspondences.

``foodvision calib tsai POINTS --ncx N --nfx N --dx MM --dy MM --cx PX --cy PX [--json]``
    POINTS: one point a line ``xw yw zw Xf Yf`` (Willson's format; mm, px).
``foodvision calib linescan POINTS [--pixel-mm MM] [--json]``
    POINTS: one pin a line ``Xw Yw u`` (mm, mm, detector px).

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
        try:
            saved = str(save_calibration(out, result, name=name, extra={"points_file": str(points)},
                                         overwrite=force))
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
@click.option("--ncx", type=float, required=True, help="Sensor elements in x (Tsai's Ncx).")
@click.option("--nfx", type=float, required=True, help="Pixels in a frame-grabber line (Tsai's Nfx).")
@click.option("--dx", type=float, required=True, help="Sensor element pitch in x, mm.")
@click.option("--dy", type=float, required=True, help="Sensor element pitch in y, mm.")
@click.option("--cx", type=float, required=True, help="Initial principal point column, px.")
@click.option("--cy", type=float, required=True, help="Initial principal point row, px.")
@click.option("--sx", type=float, default=1.0, show_default=True, help="Horizontal scale factor (kept fixed).")
@click.option("--objective", type=click.Choice(["pixel", "tsai"]), default="pixel", show_default=True,
              help="Final objective: pixel re-projection error (ML) or the text's eq. 4.20.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of tables.")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Also save the calibration file here.")
@click.option("--name", default=None, help="Camera name stored in the calibration file (e.g. A1).")
@click.option("--force", is_flag=True, help="Overwrite an existing --out file.")
def tsai_cmd(points, ncx, nfx, dx, dy, cx, cy, sx, objective, as_json, out, name, force) -> None:
    """Tsai coplanar calibration from POINTS (one 'xw yw zw Xf Yf' a line)."""
    from foodvision.camera import CalibrationError, CalibrationWarning, SensorConstants, calibrate_tsai
    data = read_points(points, 5, "'xw yw zw Xf Yf' point")
    try:
        sensor = SensorConstants(dx=dx, dy=dy, ncx=ncx, nfx=nfx, sx=sx)
        with warnings.catch_warnings():  # printed below (and in --json "warnings")
            warnings.simplefilter("ignore", CalibrationWarning)
            result = calibrate_tsai(data[:, :3], data[:, 3:], sensor, cx, cy, objective=objective)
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
    _print_footer(result, d["saved"], [
        errors_table("Error statistics (extracted vs re-projected, table 4.1 style)", result.errors),
        f"other objective ({other}): pixel RMS {alt['errors']['px']['rms']:.4f} px"])


@calib.command("linescan")
@click.argument("points", type=click.Path(exists=True, dir_okay=False))
@click.option("--pixel-mm", type=float, default=0.4, show_default=True, help="Detector pitch, mm per pixel.")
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
