"""JSON in and out: :func:`to_jsonable`, the one conversion of results to JSON values, and
:func:`read_json`, the reader of the files foodvision writes (rig files, rig descriptions)
with errors that name the file."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path, PurePath
from typing import Any

import numpy as np

__all__ = ["read_json", "to_jsonable", "NONFINITE_POLICIES"]

#: what :func:`to_jsonable` does with NaN and +-inf
NONFINITE_POLICIES = ("null", "keep", "raise")


def _key(k: Any) -> str:
    """A dict key as :func:`json.dumps` spells it (numpy scalars first become Python scalars)."""
    if isinstance(k, np.generic):
        k = k.item()
    if isinstance(k, str):
        return k
    if k is None or isinstance(k, (bool, int, float)):
        return json.dumps(k)
    return str(k)


def to_jsonable(obj: Any, *, nonfinite: str = "null") -> Any:
    """``obj`` as plain JSON values: dict, list, str, int, float, bool, None.

    The one conversion used wherever foodvision writes JSON (calibration
    files, ``--json`` output, summaries, audit records).

    Parameters
    ----------
    obj : object
        Nested dicts, lists and tuples of: Python scalars, numpy scalars and
        arrays (any shape), :class:`pathlib.PurePath` (written as its string)
        and dataclass instances (written as a dict of their fields).
    nonfinite : {"null", "keep", "raise"}, default "null"
        What to do with NaN and +-inf floats (JSON has none): ``"null"``
        writes ``null``; ``"keep"`` leaves the float (for
        :func:`json.dumps` with ``allow_nan``, or to be refused by
        ``allow_nan=False``); ``"raise"`` raises :class:`ValueError` naming
        where the value is.

    Returns
    -------
    object
        A new structure; ``obj`` is not changed.  Dict keys become strings as
        :func:`json.dumps` writes them (``1 -> "1"``, ``True -> "true"``).

    Raises
    ------
    TypeError
        An object of another type, naming it and where it is.
    ValueError
        A non-finite float with ``nonfinite="raise"``, or an unknown policy.

    Examples
    --------
    >>> import numpy as np
    >>> to_jsonable({"a": np.float32(0.5), "b": np.array([1.0, np.nan]), 3: (np.int64(2),)})
    {'a': 0.5, 'b': [1.0, None], '3': [2]}
    >>> to_jsonable([float("inf")], nonfinite="keep")
    [inf]
    """
    if nonfinite not in NONFINITE_POLICIES:
        raise ValueError(f"nonfinite must be one of {NONFINITE_POLICIES}, got {nonfinite!r}")
    return _convert(obj, nonfinite, "$")


def _convert(obj: Any, nonfinite: str, where: str) -> Any:
    if obj is None or isinstance(obj, (str, bool)):
        return obj
    if isinstance(obj, np.generic):
        obj = obj.item()
        if isinstance(obj, (bytes, complex)) or not isinstance(obj, (bool, int, float, str)):
            raise TypeError(f"{where}: a numpy {type(obj).__name__} is not JSON serialisable; convert it first")
        if isinstance(obj, (str, bool)):
            return obj
    if isinstance(obj, float):
        if math.isfinite(obj) or nonfinite == "keep":
            return float(obj)
        if nonfinite == "null":
            return None
        raise ValueError(f"{where}: {obj!r} is not a finite number and JSON has no NaN or inf; pass "
                         "nonfinite='null' to write null")
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, dict):
        return {_key(k): _convert(v, nonfinite, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_convert(v, nonfinite, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf":
            raise TypeError(f"{where}: a numpy array of dtype {obj.dtype} is not JSON serialisable; give a numeric "
                            "array")
        return _convert(obj.tolist(), nonfinite, where)
    if isinstance(obj, PurePath):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _convert(getattr(obj, f.name), nonfinite, f"{where}.{f.name}")
                for f in dataclasses.fields(obj)}
    raise TypeError(f"{where}: object of type {type(obj).__name__} is not JSON serialisable; give numbers, strings, "
                    "lists, dicts, numpy arrays, paths or dataclasses")


def read_json(path: str | os.PathLike, what: str, *, hint: str = "") -> Any:
    """The JSON document in ``path``.

    Parameters
    ----------
    path : path-like
    what : str
        What the file is, for the messages (``"rig file"``, ``"rig description"``).
    hint : str
        Appended to the missing-file message (how to make the file).

    Raises
    ------
    FileNotFoundError
        ``"<what> '<path>' does not exist[: <hint>]"``.
    ValueError
        ``"<what> '<path>' is not valid JSON: ..."`` (also for a file that is not UTF-8 text).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} '{p}' does not exist" + (f": {hint}" if hint else ""))
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what} '{p}' is not valid JSON: {exc}") from None
