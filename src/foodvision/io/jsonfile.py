"""Reading the JSON files foodvision writes (rig files, rig descriptions), with errors that name the file."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["read_json"]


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
