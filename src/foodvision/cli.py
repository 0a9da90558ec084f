"""The ``foodvision`` command line.

Every subsystem owns its command group in its own ``cli.py`` module; this file only
mounts them, so that ``foodvision --help`` stays fast (groups are imported lazily).

Groups
------
calib    : calibration of single cameras from point correspondences (issue 2)
rig      : the X-ray + laser rig: simulate, calibrate, inspect (issues 3, 4)
texture  : rotation-invariant texture features (issue 5)
walnut   : walnut data, protocol, model and sorter (issues 7, 8)
audit    : hash-chained audit logs
demo     : the end-to-end demonstration on the embedded simulators
"""

from __future__ import annotations

import importlib

import click

from foodvision import __version__

# name -> (module, attribute, short help)
_GROUPS: dict[str, tuple[str, str, str]] = {
    "calib": ("foodvision.camera.cli", "calib", "Calibrate a CCD (Tsai) or the X-ray line-scan camera from points."),
    "rig": ("foodvision.rig.cli", "rig", "X-ray + laser rig: simulate, calibrate, inspect."),
    "texture": ("foodvision.texture.cli", "texture", "Rotation-invariant texture features."),
    "walnut": ("foodvision.walnut.cli", "walnut", "Backlit walnut data, evaluation protocol, model and sorter."),
    "audit": ("foodvision.io.cli", "audit", "Verify hash-chained audit logs."),
    "demo": ("foodvision.demo", "demo", "Run the end-to-end demo on the embedded simulators."),
}


class _LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(_GROUPS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in _GROUPS:
            return None
        module, attr, _ = _GROUPS[cmd_name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, _GROUPS[name][2]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="foodvision")
def main() -> None:
    """foodvision: X-ray + laser poultry inspection and backlit walnut sorting."""
