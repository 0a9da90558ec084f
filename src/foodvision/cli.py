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
    "rig": ("foodvision.cli", "rig", "X-ray + laser rig: simulate, calibrate, inspect."),
    "texture": ("foodvision.texture.cli", "texture", "Rotation-invariant texture features."),
    "walnut": ("foodvision.cli", "walnut", "Backlit walnut data, evaluation protocol, model and sorter."),
    "audit": ("foodvision.io.cli", "audit", "Verify hash-chained audit logs."),
    "demo": ("foodvision.demo", "demo", "Run the end-to-end demo on the embedded simulators."),
    "xray": ("foodvision.xray.detect_cli", "xray", "X-ray-only contaminant detection on ordinary grey images."),
}


class LazyGroup(click.Group):
    """A click group whose commands live in other modules and are imported on use.

    ``commands`` maps a command name to ``(module, attribute, short help)``.
    """

    def __init__(self, *args, lazy_commands: dict[str, tuple[str, str, str]] | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.lazy_commands = dict(lazy_commands or {})

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(self.lazy_commands) | set(super().list_commands(ctx)))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.lazy_commands:
            module, attr, _ = self.lazy_commands[cmd_name]
            return getattr(importlib.import_module(module), attr)
        return super().get_command(ctx, cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, self.lazy_commands[name][2] if name in self.lazy_commands
                 else (super().get_command(ctx, name).get_short_help_str()))
                for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, lazy_commands=_GROUPS, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="foodvision")
def main() -> None:
    """foodvision: X-ray + laser poultry inspection and backlit walnut sorting."""


# Groups whose commands come from several subsystems.
@click.group(cls=LazyGroup, lazy_commands={
    "simulate": ("foodvision.rig.cli", "simulate", "Simulate the calibration pass (and K fillets) into a recording."),
    "calibrate": ("foodvision.rig.cli", "calibrate", "Calibrate the four CCDs and the X-ray camera from a recording."),
    "inspect": ("foodvision.xray.cli", "inspect", "Thickness-compensated contaminant detection on a recording."),
})
def rig() -> None:
    """The X-ray + laser poultry rig: simulate, calibrate, inspect."""


@click.group(cls=LazyGroup, lazy_commands={
    "synth": ("foodvision.walnut.cli", "synth", "Generate a synthetic backlit walnut dataset."),
    "evaluate": ("foodvision.walnut.cli", "evaluate", "Run the evaluation protocol of section 5.5 on a dataset."),
    "train": ("foodvision.walnut.cli", "train", "Train a shell/meat model on a dataset."),
    "classify": ("foodvision.walnut.cli", "classify", "Classify fragment images with a trained model."),
    "sort": ("foodvision.sorter.cli", "sort", "Run the real-time sorter on a simulated line."),
})
def walnut() -> None:
    """Backlit walnut shell/meat separation: data, protocol, model and sorter."""
