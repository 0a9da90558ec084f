"""Atomic file writes: nothing is ever half-written, nothing overwritten silently.

A write goes to a temporary file in the destination folder, is flushed and
fsync'ed, then renamed over the destination (``os.replace`` is atomic on POSIX
and Windows).  By default an existing destination is an error: pass
``overwrite=True`` to replace it on purpose.

Permissions: a written file gets the mode an ordinary ``open`` would give it,
0666 less the process umask (0644 under the usual umask 022), like the audit
logs and TIFFs written directly; only the signing key is 0600
(:mod:`foodvision.io.signing`).  Pass ``file_mode`` to choose another.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from foodvision.io.jsonfile import to_jsonable

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "json_default",
           "new_run_dir", "atomic_write_npz", "default_file_mode", "remove_if_empty"]


def _umask() -> int:
    """The process umask, read without changing it where /proc allows (else set and restored)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    m = os.umask(0o022)
    os.umask(m)
    return m


def default_file_mode() -> int:
    """Mode of the files written here: 0666 less the umask (0644 under umask 022)."""
    return 0o666 & ~_umask()


def _check_destination(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise FileExistsError(
            f"refusing to overwrite existing file '{path}': pass overwrite=True "
            "(or --force on the command line) to replace it, or choose another path"
        )
    if not path.parent.exists():
        raise FileNotFoundError(f"folder '{path.parent}' for '{path.name}' does not exist: create it first")


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", *, overwrite: bool = False,
                 encoding: str | None = "utf-8", file_mode: int | None = None) -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path``; on success rename it onto ``path``.

    Parameters
    ----------
    path : path-like
        Destination file.
    mode : {"w", "wb"}
        Text or binary.
    overwrite : bool
        Replace an existing destination.  If False (default) an existing file
        raises :class:`FileExistsError`.
    encoding : str or None
        Text encoding (ignored for binary mode).
    file_mode : int, optional
        Permission bits of the file; default :func:`default_file_mode` (0644
        under umask 022).

    Yields
    ------
    file object
        Write to it; the destination appears only if the block exits cleanly.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    _check_destination(path, overwrite)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, default_file_mode() if file_mode is None else file_mode)
        kwargs = {} if "b" in mode else {"encoding": encoding, "newline": ""}
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        if not overwrite and path.exists():
            raise FileExistsError(f"'{path}' appeared while it was being written; not overwriting it")
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if exc.filename is None:  # a failed write() names no file: name the destination (e.g. disk full)
            raise type(exc)(exc.errno, exc.strerror, str(path)) from exc
        raise
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically and return the path."""
    with atomic_write(path, "wb", overwrite=overwrite) as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str, *, overwrite: bool = False) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and return the path."""
    with atomic_write(path, "w", overwrite=overwrite) as fh:
        fh.write(text)
    return Path(path)


def atomic_write_npz(path: str | os.PathLike, arrays: dict[str, Any], *, overwrite: bool = False,
                     compresslevel: int | None = None) -> Path:
    """``np.savez_compressed`` of ``arrays`` (name -> array) to ``path``, written atomically; return the path.

    ``compresslevel`` (0-9, zlib's levels) trades size for time; None is numpy's default (zlib's 6),
    0 stores the members uncompressed (as ``np.savez``).  ``np.load`` reads any level.
    """
    buf = io.BytesIO()
    if compresslevel is None:
        np.savez_compressed(buf, **arrays)
    else:
        import zipfile

        if not (isinstance(compresslevel, int) and 0 <= compresslevel <= 9):
            raise ValueError(f"compresslevel must be an int in 0..9 (zlib levels) or None, got {compresslevel!r}")
        # the layout of np.savez_compressed: one NAME.npy member per array
        # level 0: members stored (np.savez's layout), else deflated at that level
        method = zipfile.ZIP_STORED if compresslevel == 0 else zipfile.ZIP_DEFLATED
        with zipfile.ZipFile(buf, "w", compression=method, compresslevel=compresslevel or None) as zf:
            for name, value in arrays.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
    return atomic_write_bytes(path, buf.getvalue(), overwrite=overwrite)


def json_default(obj: Any) -> Any:
    """``json.dumps`` fallback (``default=``) for numpy scalars and arrays, paths and dataclasses.

    :func:`foodvision.io.jsonfile.to_jsonable` with non-finite floats kept, so
    that ``json.dumps(..., allow_nan=False)`` still refuses them; other types
    raise :class:`TypeError` as ``json`` expects.
    """
    return to_jsonable(obj, nonfinite="keep")


def atomic_write_json(path: str | os.PathLike, obj: Any, *, overwrite: bool = False, indent: int = 2) -> Path:
    """Serialise ``obj`` (numpy-aware) and write it to ``path`` atomically."""
    text = json.dumps(obj, indent=indent, default=json_default, allow_nan=False)
    return atomic_write_text(path, text + "\n", overwrite=overwrite)


def new_run_dir(base: str | os.PathLike, prefix: str = "run-") -> Path:
    """Create and return a new numbered folder ``base/run-NNN`` (the first free number).

    Used by commands that write a set of results per run (``foodvision demo``,
    ``foodvision walnut sort``), so that a second run never overwrites the first.
    The folder is created with ``mkdir(exist_ok=False)``, so two concurrent runs
    cannot get the same folder.
    """
    base = Path(base)
    base.mkdir(parents=True, exist_ok=True)
    n = 1
    while True:
        run = base / f"{prefix}{n:03d}"
        try:
            run.mkdir()
            return run
        except FileExistsError:
            n += 1


def remove_if_empty(folder: str | os.PathLike) -> bool:
    """Remove ``folder`` if it holds nothing (a run that failed before writing); return True if removed.

    Never removes a file: a folder with anything in it stays.
    """
    try:
        os.rmdir(folder)
    except OSError:
        return False
    return True
