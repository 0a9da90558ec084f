"""The ``foodvision`` command line.

Every subsystem owns its command group in its own ``cli.py`` module; this file only
mounts them, so that ``foodvision --help`` stays fast (groups are imported lazily).

Groups
------
calib    : calibration of single cameras from point correspondences (Tsai CCD, X-ray line-scan)
rig      : the X-ray + laser rig: simulate, calibrate, inspect
texture  : rotation-invariant texture features
walnut   : walnut data, protocol, model and sorter
audit    : hash-chained audit logs
records  : the results database: query, lot reports, migrations
demo     : the end-to-end demonstration on the embedded simulators
serve    : the live operator page of a finished run (``--serve`` serves a running one)

Options of the top-level group set up logging for every command (:mod:`foodvision._log`):
``-v/--verbose`` (repeatable: INFO, then DEBUG; default WARNING, on stderr),
``--log-file PATH`` (append to PATH) and ``--log-json`` (one JSON object per line).
"""

from __future__ import annotations

import errno
import importlib
import logging
import os
import re

import click

from foodvision import __version__, _log

logger = logging.getLogger(__name__)

# name -> (module, attribute, short help)
_GROUPS: dict[str, tuple[str, str, str]] = {
    "calib": ("foodvision.camera.cli", "calib", "Calibrate a CCD (Tsai) or the X-ray line-scan camera from points."),
    "rig": ("foodvision.cli", "rig", "X-ray + laser rig: simulate, calibrate, inspect."),
    "texture": ("foodvision.texture.cli", "texture", "Rotation-invariant texture features."),
    "walnut": ("foodvision.cli", "walnut", "Backlit walnut data, evaluation protocol, model and sorter."),
    "audit": ("foodvision.io.cli", "audit", "Verify hash-chained audit logs."),
    "archive": ("foodvision.archive.cli", "archive", "Re-inspect archived recordings, locally or on a Dask cluster."),
    "camera": ("foodvision.acquire.cli", "camera", "Cameras of the GenICam stack: list, info."),
    "record": ("foodvision.acquire.cli", "record", "Record a line into an appendable shift store; describe one."),
    "records": ("foodvision.records.cli", "records", "Production records: query and report the results database."),
    "demo": ("foodvision.demo", "demo", "Run the end-to-end demo on the embedded simulators."),
    "plc": ("foodvision.plc.cli", "plc", "PLC link: OPC UA / Modbus TCP simulator servers."),
    "serve": ("foodvision.web.cli", "serve", "Serve the live operator page of a finished run."),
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


_DISK_FULL = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)}


def _disk_full_error(exc: BaseException) -> OSError | None:
    """The ENOSPC/EDQUOT ``OSError`` in the cause/context chain of ``exc``, if any."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in _DISK_FULL:
            return exc
        if isinstance(exc, OSError) and exc.errno is None and re.search(r"\d+ requested and \d+ written", str(exc)):
            # numpy's ndarray.tofile (used by tifffile) reports a short write without errno: the disk filled up
            return OSError(errno.ENOSPC, f"{os.strerror(errno.ENOSPC)} ({exc})", exc.filename)
        exc = exc.__cause__ or exc.__context__
    return None


def _out_argument(args: list[str]) -> str | None:
    """The value of ``--out``/``--audit``/``--log-file`` in the remaining arguments, for a message."""
    for i, a in enumerate(args):
        for opt in ("--out", "--audit", "--log-file"):
            if a == opt and i + 1 < len(args):
                return args[i + 1]
            if a.startswith(opt + "="):
                return a.split("=", 1)[1]
    return None


class RootGroup(LazyGroup):
    """The top-level group: a full disk (``ENOSPC``/``EDQUOT``) anywhere under any command is
    reported as one message naming the path, with exit code 1, instead of a traceback."""

    def invoke(self, ctx: click.Context):
        args = [*getattr(ctx, "_protected_args", []), *ctx.args]
        try:
            return super().invoke(ctx)
        except Exception as exc:
            full = _disk_full_error(exc)
            if full is None:
                raise
            where = full.filename or full.filename2
            where = f"'{where}'" if where else (f"under '{_out_argument(args)}'" if _out_argument(args)
                                                 else "(the writer did not name the file)")
            logger.error("disk full writing %s: %s", where, full.strerror)
            raise click.ClickException(
                f"disk full: cannot write {where} ({full.strerror}); free space on that file system or "
                "write elsewhere, then rerun (files written atomically before the failure are complete; "
                "the one being written was not created)") from exc


@click.group(cls=RootGroup, lazy_commands=_GROUPS, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="foodvision")
@click.option("-v", "--verbose", count=True,
              help="Log more on stderr: -v INFO, -vv DEBUG (default: warnings and errors only).")
@click.option("--log-file", type=click.Path(dir_okay=False, writable=True), default=None, metavar="PATH",
              help="Also append the log (INFO and above; DEBUG with -vv) to PATH; never truncated.")
@click.option("--log-json", is_flag=True,
              help="Write the log as one JSON object per line (time, level, logger, message, extra fields).")
@click.pass_context
def main(ctx: click.Context, verbose: int, log_file: str | None, log_json: bool) -> None:
    """foodvision: X-ray + laser poultry inspection and backlit walnut sorting."""
    try:
        _log.configure(verbose, log_file, log_json)
    except (ValueError, OSError) as exc:
        raise click.BadParameter(str(exc), param_hint="'--log-file'") from exc
    ctx.call_on_close(_log.reset)
    logger.debug("foodvision %s: command %s", __version__, ctx.invoked_subcommand,
                 extra={"command": ctx.invoked_subcommand})


# Groups whose commands come from several subsystems.
@click.group(cls=LazyGroup, lazy_commands={
    "simulate": ("foodvision.rig.cli", "simulate", "Simulate the calibration pass (and K fillets) into a recording."),
    "calibrate": ("foodvision.rig.cli", "calibrate", "Calibrate the four CCDs and the X-ray camera from a recording."),
    "inspect": ("foodvision.xray.cli", "inspect", "Thickness-compensated contaminant detection on a recording."),
    "design": ("foodvision.rig.cli", "design", "Dose budget: bone recall and false positives against photons."),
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
