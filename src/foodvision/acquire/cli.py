"""``foodvision camera list | info URI``: what the camera stack sees."""

from __future__ import annotations

import json
import sys

import click

__all__ = ["camera"]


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
