"""Logging set-up of the ``foodvision`` logger hierarchy.

Every module logs through ``logging.getLogger(__name__)``, so that all loggers of the
package are children of ``foodvision``.  As a library, foodvision installs no handler of
its own (only a :class:`logging.NullHandler`, in ``foodvision/__init__.py``): an
application that imports it configures logging as it likes.  The command line calls
:func:`configure` once, from the options of the top-level ``foodvision`` group:

================  =====================================================================
option            effect
================  =====================================================================
(none)            WARNING and above to stderr, as ``LEVEL logger: message``
``-v``            INFO and above
``-vv``           DEBUG and above (more ``-v`` change nothing)
``--log-file P``  also append every record at INFO and above (DEBUG with ``-vv``) to P;
                  an existing file is appended to, never truncated
``--log-json``    every handler writes one JSON object per line instead of text
================  =====================================================================

A JSON line holds ``time`` (ISO 8601, UTC, microseconds), ``level``, ``logger`` and
``message``, then every field given through ``extra=`` (e.g. ``run_id``), and
``exception`` (the formatted traceback) when the record carries one.  Values that JSON
cannot hold are written as their ``repr``.

>>> import json, logging
>>> record = logging.LogRecord("foodvision.demo", logging.INFO, __file__, 1, "run %d", (3,), None)
>>> record.run_id = "run-003"
>>> line = json.loads(JsonFormatter().format(record))
>>> line["level"], line["logger"], line["message"], line["run_id"]
('INFO', 'foodvision.demo', 'run 3', 'run-003')
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import sys
from pathlib import Path

__all__ = ["LOGGER_NAME", "JsonFormatter", "configure", "reset", "level_for_verbosity", "quiet_library",
           "package_levels", "forward_records", "emit_forwarded"]

#: Name of the root of the package's logger hierarchy.
LOGGER_NAME = "foodvision"

#: Text format of the handlers when ``--log-json`` is not given.
TEXT_FORMAT = "%(levelname)s %(name)s: %(message)s"
TEXT_FORMAT_FILE = "%(asctime)s %(levelname)s %(name)s: %(message)s"

# attributes every LogRecord has; anything else on a record came through ``extra=``
_STANDARD = frozenset(vars(logging.LogRecord("x", logging.INFO, "x", 0, "", None, None))) | {"message", "asctime"}

# marks the handlers that configure() installed, so that a second call replaces them
_OURS = "_foodvision_handler"


class JsonFormatter(logging.Formatter):
    """Format a record as one JSON object on one line.

    Keys: ``time`` (ISO 8601 UTC), ``level``, ``logger``, ``message``, then the
    record's ``extra`` fields in the order given, then ``exception`` if any.
    """

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, object] = {
            "time": _dt.datetime.fromtimestamp(record.created, _dt.UTC).isoformat(timespec="microseconds"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        for key, value in vars(record).items():
            if key not in _STANDARD and not key.startswith("_") and key not in out:
                out[key] = value
        if record.exc_info:
            out["exception"] = self.formatException(record.exc_info)
        elif record.exc_text:
            out["exception"] = record.exc_text
        if record.stack_info:
            out["stack"] = self.formatStack(record.stack_info)
        return json.dumps(out, default=repr, ensure_ascii=False)


def level_for_verbosity(verbosity: int) -> int:
    """The stderr level for a count of ``-v``: 0 WARNING, 1 INFO, 2 or more DEBUG.

    >>> [logging.getLevelName(level_for_verbosity(v)) for v in (0, 1, 2, 5)]
    ['WARNING', 'INFO', 'DEBUG', 'DEBUG']
    """
    if not isinstance(verbosity, int) or isinstance(verbosity, bool) or verbosity < 0:
        raise ValueError(f"verbosity must be a non-negative int (the count of -v), got {verbosity!r}")
    return (logging.WARNING, logging.INFO)[verbosity] if verbosity < 2 else logging.DEBUG


def reset() -> None:
    """Remove and close the handlers that :func:`configure` installed (others stay)."""
    logger = logging.getLogger(LOGGER_NAME)
    for handler in [h for h in logger.handlers if getattr(h, _OURS, False)]:
        logger.removeHandler(handler)
        handler.close()
    logger.setLevel(logging.NOTSET)


def configure(verbosity: int = 0, log_file: str | Path | None = None, json_lines: bool = False,
              stream=None) -> logging.Logger:
    """Send the ``foodvision`` loggers' records to stderr (and a file), replacing a previous set-up.

    Parameters
    ----------
    verbosity : int, default 0
        Count of ``-v``: stderr shows WARNING (0), INFO (1) or DEBUG (2 or more) and above.
    log_file : str or Path, optional
        Also append records at INFO and above (DEBUG when ``verbosity >= 2``) to this file;
        its folder must exist.  The file is appended to, never truncated.
    json_lines : bool, default False
        Write one JSON object per line (:class:`JsonFormatter`) instead of text, on every handler.
    stream : file-like, optional
        Where the console handler writes; default ``sys.stderr`` at the time of the call.

    Returns
    -------
    logging.Logger
        The ``foodvision`` logger.

    Raises
    ------
    ValueError
        If ``verbosity`` is not a non-negative int or the folder of ``log_file`` does not exist.
    """
    level = level_for_verbosity(verbosity)
    path = None
    if log_file is not None:
        path = Path(log_file)
        if path.is_dir():
            raise ValueError(f"log_file must be a file path, got the folder {str(path)!r}; give a file name in it")
        if not path.parent.is_dir():
            raise ValueError(f"log_file {str(path)!r}: its folder {str(path.parent)!r} does not exist; create it first")
    reset()
    logger = logging.getLogger(LOGGER_NAME)
    console = logging.StreamHandler(sys.stderr if stream is None else stream)
    console.setLevel(level)
    console.setFormatter(JsonFormatter() if json_lines else logging.Formatter(TEXT_FORMAT))
    setattr(console, _OURS, True)
    logger.addHandler(console)
    file_level = min(level, logging.INFO)
    if path is not None:
        fh = logging.FileHandler(path, mode="a", encoding="utf-8")
        fh.setLevel(file_level)
        fh.setFormatter(JsonFormatter() if json_lines else logging.Formatter(TEXT_FORMAT_FILE))
        setattr(fh, _OURS, True)
        logger.addHandler(fh)
    logger.setLevel(file_level if path is not None else level)
    return logger


def quiet_library(name: str, level: int = logging.WARNING) -> None:
    """Raise a third-party library's logger to ``level``, unless a level was set for it already.

    For protocol stacks (``asyncua``) whose routine messages (sessions opened, the
    simulator's unsecured endpoint) would flood the line's log; a user's own setting of
    that logger wins.
    """
    lib = logging.getLogger(name)
    if lib.level == logging.NOTSET or lib.level < level:
        lib.setLevel(level)


# ---------------------------------------------------------------------- records of a child process
def package_levels() -> dict[str, int]:
    """Levels of this process's ``foodvision`` loggers: the package's effective one, and those set explicitly.

    A child process (:mod:`foodvision.io.sidecar`) applies them with :func:`forward_records`.
    """
    out = {LOGGER_NAME: logging.getLogger(LOGGER_NAME).getEffectiveLevel()}
    for name, lg in list(logging.root.manager.loggerDict.items()):
        if name.startswith(LOGGER_NAME + ".") and isinstance(lg, logging.Logger) and lg.level:
            out[name] = lg.level
    return out


class _ForwardHandler(logging.Handler):
    """Hands each record to ``send`` as ``("log", logger name, level, message with traceback, extra fields)``."""

    def __init__(self, send) -> None:
        super().__init__()
        self._send = send

    def emit(self, record: logging.LogRecord) -> None:
        import pickle

        try:
            text = record.getMessage()
            if record.exc_info:
                text += "\n" + logging.Formatter().formatException(record.exc_info)
            extra = {}
            for k, v in vars(record).items():
                if k not in _STANDARD:
                    try:
                        pickle.dumps(v)
                    except Exception:  # noqa: BLE001 - not picklable: left out
                        continue
                    extra[k] = v
            self._send(("log", record.name, record.levelno, text, extra))
        except Exception:  # noqa: BLE001 - the receiver is gone: nothing to tell
            pass


def forward_records(send, levels: dict[str, int]) -> None:
    """In a child process: set the parent's ``levels`` (:func:`package_levels`) and hand every record to ``send``."""
    logging.getLogger().addHandler(_ForwardHandler(send))
    for name, level in levels.items():
        logging.getLogger(name).setLevel(level)


def emit_forwarded(name: str, level: int, text: str, extra: dict, prefix: str = "") -> None:
    """Log a record forwarded by a child process through this process's logger ``name`` (with its ``extra``)."""
    logging.getLogger(name).log(level, "%s%s", prefix, text, extra=extra)
