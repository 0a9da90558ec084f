"""``foodvision xray detect``: X-ray-only contaminant detection on ordinary grey images."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from foodvision._cliparams import NONNEGATIVE, POSITIVE, RATE

__all__ = ["detect", "photons", "xray"]


@click.command("detect")
@click.argument("images", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--pixel-mm", "pixel_mm", type=POSITIVE, default=0.4, show_default=True,
              help="Pixel size at the product (mm): sets the filter and background scales.")
@click.option("--polarity", type=click.Choice(["auto", "bright", "dark"]), default="auto", show_default=True,
              help="Contaminants brighter or darker than tissue; auto decides from each image.")
@click.option("--false-alarm-rate", "false_alarm_rate", type=RATE, default=1e-2, show_default=True,
              help="Expected noise-only detections per image (sets the random-field threshold).")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Folder for the overlay PNGs (IMAGE-stem.overlay.png) and results.json; created if missing.")
@click.option("--force", is_flag=True, help="Replace existing overlays / results in --out.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def detect(images, pixel_mm, polarity, false_alarm_rate, out, force, as_json):
    """Detect bone fragments, thin bones and foreign bodies in X-ray IMAGES (TIFF, PNG, JPEG; 8/16 bit)."""
    from foodvision.io.atomic import atomic_write_bytes, atomic_write_text
    from foodvision.xray.xonly import detect_xonly, overlay, read_grey

    def fail(msg):
        click.echo(f"error: {msg}", err=True)  # unwrapped, so paths stay whole
        sys.exit(2)

    for p in images:
        if not Path(p).is_file():
            fail(f"IMAGES: file {p!r} does not exist (give paths of TIFF/PNG/JPEG images)")
    outdir = None
    if out is not None:
        outdir = Path(out)
        outdir.mkdir(parents=True, exist_ok=True)
    results = []
    for n, p in enumerate(images):
        try:
            img = read_grey(p)
            res = detect_xonly(img, pixel_mm=pixel_mm, polarity=polarity, false_alarm_rate=false_alarm_rate)
        except ValueError as exc:
            fail(f"{p}: {exc}")
        entry = {"path": str(p), **res.to_dict()}
        if outdir is not None:
            import io

            from PIL import Image

            buf = io.BytesIO()
            Image.fromarray(overlay(img, res)).save(buf, format="PNG")
            target = outdir / f"{Path(p).stem}.overlay.png"
            try:
                atomic_write_bytes(target, buf.getvalue(), overwrite=force)
            except FileExistsError as exc:
                fail(str(exc))
            entry["overlay"] = str(target)
        results.append(entry)
        if not as_json:
            click.echo(f"[{n + 1}/{len(images)}] {p}: {res.decision}", err=True)
    doc = {"images": results, "pixel_mm": pixel_mm, "false_alarm_rate": false_alarm_rate}
    if outdir is not None:
        try:
            atomic_write_text(outdir / "results.json", json.dumps(doc, indent=1), overwrite=force)
        except FileExistsError as exc:
            fail(str(exc))
    if as_json:
        click.echo(json.dumps(doc))
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"xray detect (false-alarm rate {false_alarm_rate} per image)")
    for h in ("image", "polarity", "decision", "score", "detections", "strongest (row, col, size mm, z)"):
        t.add_column(h)
    for e in results:
        d = e["detections"][0] if e["detections"] else None
        t.add_row(Path(e["path"]).name, e["polarity"], e["decision"], f"{e['score']:.2f}", str(len(e["detections"])),
                  "-" if d is None else f"{d['row']:.0f}, {d['col']:.0f}, {d['size_mm']:.1f}, {d['score']:.1f}")
    Console().print(t)


@click.command("photons")
@click.option("--kvp", type=POSITIVE, default=80.0, show_default=True, help="Tube voltage (kV).")
@click.option("--ma", "tube_current_ma", type=POSITIVE, default=6.0, show_default=True, help="Tube current (mA).")
@click.option("--line-ms", "line_time_ms", type=POSITIVE, default=0.952, show_default=True,
              help="Line (integration) time (ms).")
@click.option("--sdd-mm", "source_detector_mm", type=POSITIVE, default=600.0, show_default=True,
              help="Source-detector distance (mm).")
@click.option("--pixel-mm", "pixel_mm", type=POSITIVE, default=0.4, show_default=True,
              help="Detector pixel pitch (mm).")
@click.option("--tdi", "tdi_stages", type=int, default=1, show_default=True, help="TDI stages.")
@click.option("--al-mm", "al_mm", type=NONNEGATIVE, default=1.0, show_default=True,
              help="Added aluminium filtration (mm).")
@click.option("--scintillator", type=click.Choice(["gos", "csi"]), default="gos", show_default=True)
@click.option("--screen-mm", "screen_mm", type=POSITIVE, default=0.8, show_default=True,
              help="Scintillator thickness (mm).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def photons(kvp, tube_current_ma, line_time_ms, source_detector_mm, pixel_mm, tdi_stages, al_mm, scintillator,
            screen_mm, as_json):
    """Photons per pixel and line of a rig (SpekPy spectrum, xraydb screen absorption)."""
    from foodvision.physics import (
        DetectorModel,
        RigPhysics,
        TubeSpectrum,
        photons_per_pixel_line,
    )

    try:
        rig = RigPhysics(spectrum=TubeSpectrum(kvp=kvp, added=(("Al", al_mm),)), tube_current_ma=tube_current_ma,
                         line_time_ms=line_time_ms, source_detector_mm=source_detector_mm,
                         detector=DetectorModel(scintillator=scintillator, thickness_mm=screen_mm, pixel_mm=pixel_mm,
                                                tdi_stages=tdi_stages))
        d = photons_per_pixel_line(rig)
    except ValueError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    if as_json:
        click.echo(json.dumps(d))
    else:
        for k, v in d.items():
            click.echo(f"{k:22s} {v:.4g}" if isinstance(v, float) else f"{k:22s} {v}")


@click.group("xray")
def xray() -> None:
    """X-ray-only inspection of ordinary X-ray images (no laser range)."""


xray.add_command(detect)
xray.add_command(photons)
