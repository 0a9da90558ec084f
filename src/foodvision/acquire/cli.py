"""``foodvision camera list | info URI``: what the camera stack sees."""

from __future__ import annotations

import json
import sys

import click
import numpy as np

from foodvision._cliparams import FiniteFloat

__all__ = ["camera", "record"]


@click.group("camera")
def camera() -> None:
    """Cameras of the GenICam stack (pylon): list them, show one's features and limits."""


@camera.command("list")
@click.option("--emulators", type=click.IntRange(min=0), default=1, show_default=True,
              help="Emulated devices pylon creates (PYLON_CAMEMU), if not set in the environment.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list.")
def list_cmd(emulators: int, as_json: bool) -> None:
    """List the cameras the stack sees, with their URIs."""
    from foodvision.acquire.pylon import list_cameras
    from foodvision.acquire.settings import CameraConfigError

    try:
        cams = list_cameras(emulators)
    except CameraConfigError as exc:
        raise click.ClickException(str(exc)) from None
    if as_json:
        click.echo(json.dumps(cams))
        return
    if not cams:
        click.echo("no camera found")
    k = 0
    for c in cams:
        uri = c["uri"]
        if c["device_class"] == "BaslerCamEmu":
            uri, k = f"pylon://emulator/{k}", k + 1
        click.echo(f"{uri:28s} {c['vendor']} {c['model']} (serial {c['serial']}, {c['device_class']})")


@camera.command("info")
@click.argument("uri")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def info_cmd(uri: str, as_json: bool) -> None:
    """Show the device at URI and the GenICam features a line sets, with values and limits."""
    from foodvision.acquire.pylon import PylonCamera
    from foodvision.acquire.settings import CameraConfigError

    try:
        with PylonCamera(uri) as cam:
            info = cam.info()
    except (CameraConfigError, ValueError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    if as_json:
        click.echo(json.dumps(info, default=str))
        return
    click.echo(f"{info['vendor']} {info['model']} serial {info['serial']} ({info['device_class']})")
    for name, f in info["features"].items():
        lim = ""
        if "min" in f:
            lim = f"  [{f['min']:g} .. {f['max']:g}" + (f" step {f['inc']}" if f.get("inc") else "") + "]"
        elif f.get("symbols"):
            lim = "  {" + ", ".join(f["symbols"]) + "}"
        click.echo(f"  {name:28s} {f['value']!s:>14s}{lim}{'' if f['writable'] else '  (read-only)'}")


class _RecordGroup(click.Group):
    """``record`` records when given no subcommand (``record --simulate walnut --out STORE``)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] in self.commands:
            ctx.meta["record_sub"] = True
        return super().parse_args(ctx, args)


@click.group("record", cls=_RecordGroup, invoke_without_command=True)
@click.option("--simulate", type=click.Choice(["walnut", "rig"]), default=None,
              help="Record a twin instead of a camera: the simulated walnut conveyor, or the poultry rig's "
                   "fillet pass (X-ray lines and the four CCDs' stripe profiles).")
@click.option("--camera", "camera_uri", default=None, metavar="URI", help="Record this camera (pylon://...).")
@click.option("--out", type=click.Path(file_okay=False), default=None, help="New shift store folder.")
@click.option("--seconds", type=FiniteFloat(min=0, min_open=True), default=10.0, show_default=True,
              help="Seconds of belt to record.")
@click.option("--fillets", type=click.IntRange(min=1), default=None,
              help="With --simulate rig: fillets crossing the rig (default 2).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the simulated line.")
@click.option("--lines-per-frame", type=click.IntRange(min=1), default=128, show_default=True,
              help="Camera lines per frame.")
@click.option("--trigger-source", default="Line1", show_default=True,
              help="Frame-start trigger of the camera; 'Software' for an emulated device.")
@click.option("--chunk-lines", type=click.IntRange(min=1), default=512, show_default=True,
              help="Lines per stored chunk (the most a crash can lose).")
@click.option("--json", "as_json", is_flag=True, help="Print the store's description as JSON at the end.")
@click.pass_context
def record(ctx: click.Context, simulate: str | None, camera_uri: str | None, out: str | None, seconds: float,
           fillets: int | None, seed: int, lines_per_frame: int, trigger_source: str, chunk_lines: int,
           as_json: bool) -> None:
    """Record a line (a camera, the simulated walnut conveyor or the poultry rig's twin) into an
    appendable shift store.

    `foodvision record info STORE` describes a store; `foodvision walnut sort --recording STORE`
    and `foodvision rig inspect STORE --rig RIG.json` replay one, complete or not.
    """
    if ctx.invoked_subcommand is not None:
        return
    from foodvision.io.store import ShiftStore, ShiftStoreWriter, StoreError

    if (simulate is None) == (camera_uri is None):
        raise click.UsageError("give exactly one source: --simulate walnut or --camera URI")
    if out is None:
        raise click.UsageError("--out STORE is required")
    if fillets is not None and simulate != "rig":
        raise click.UsageError("--fillets is for --simulate rig (the walnut line records --seconds)")
    if simulate == "rig":
        from foodvision.io.store import RigStore
        from foodvision.sim.rig_store import record_rig_twin

        try:
            record_rig_twin(out, fillets=fillets or 2, seed=seed, chunk_ticks=chunk_lines)
        except (StoreError, FileExistsError, FileNotFoundError, ValueError) as exc:
            raise click.ClickException(str(exc)) from None
        d = RigStore(out).describe()
        click.echo(json.dumps(d) if as_json else f"recorded {d['lines']} ticks of the rig into {out} ({d['format']})")
        return
    try:
        if simulate:
            from foodvision.sim.walnut_line import LineConfig, SimulatedLine

            cfg = LineConfig()
            line = SimulatedLine(cfg, seed=seed)
            meta = {"line": "walnut", "source": "simulated", "seed": seed, "line_rate_hz": cfg.line_rate_hz,
                    "mm_per_px": cfg.mm_per_px, "line_config": cfg.to_dict()}
            blocks = line.blocks(seconds)
            width = cfg.width_px
        else:
            from foodvision.acquire.process import AcquisitionSpec, ProcessCamera
            from foodvision.acquire.settings import CameraConfigError, CameraSettings
            from foodvision.acquire.source import CameraBlockSource
            from foodvision.sim.walnut_line import LineConfig

            cfg = LineConfig()
            n_frames = int(-(-seconds * cfg.line_rate_hz // lines_per_frame))
            software = trigger_source == "Software"
            # grabbed by a child process (shared-memory ring); software triggers wait for the writer
            spec = AcquisitionSpec(camera_uri, CameraSettings(width=cfg.width_px, height=lines_per_frame,
                                                              trigger_source=trigger_source),
                                   frames=n_frames, software_trigger=software, wait_for_reader=software)
            try:
                cam = ProcessCamera(spec).open()
            except CameraConfigError as exc:
                raise click.BadParameter(str(exc), param_hint="--camera") from None
            ctx.call_on_close(cam.close)
            src = CameraBlockSource(cam)
            blocks = iter(src)
            width = cfg.width_px
            meta = {"line": "walnut", "source": camera_uri, "line_rate_hz": cfg.line_rate_hz,
                    "mm_per_px": cfg.mm_per_px, "device": cam.device}
        with ShiftStoreWriter(out, width, chunk_lines=chunk_lines, meta=meta) as w:
            for b in blocks:
                w.append(b.image, np.arange(b.tick0, b.tick0 + b.n_lines, dtype=np.int64))
    except (StoreError, FileExistsError, FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    d = ShiftStore(out).describe()
    click.echo(json.dumps(d) if as_json else f"recorded {d['lines']} lines into {out} ({d['format']})")


@record.command("info")
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def record_info(store: str, as_json: bool) -> None:
    """Describe a shift store: lines safely stored, complete or not, format."""
    from foodvision.io.store import StoreError, open_store

    try:
        d = open_store(store).describe()
    except StoreError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    if as_json:
        click.echo(json.dumps(d))
    elif d.get("line") == "poultry":
        click.echo(f"{store}: {d['lines']} ticks of the poultry rig (X-ray {d['n_pixels']} px, cameras "
                   f"{', '.join(d['cameras'])}), {d['chunks']} chunks, "
                   f"{'complete' if d['complete'] else 'INCOMPLETE (writer did not close)'}; {d['format']}")
    else:
        click.echo(f"{store}: {d['lines']} lines x {d['width']} ({d['dtype']}), {d['chunks']} chunks, "
                   f"{'complete' if d['complete'] else 'INCOMPLETE (writer did not close)'}; {d['format']}")
