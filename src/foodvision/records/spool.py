"""The local spool: operations the database could not take yet, in order, on disk.

One JSON object per line: ``{"op": "run_start" | "decisions" | "run_end", "rows": [...]}``.
Each append is one ``write`` + ``flush`` + ``fsync``, so an acknowledged operation survives
a crash; a torn last line (a crash during the append) is skipped when read back.  The spool
is replayed in order and removed once the database holds all of it; since every row has an
idempotent key, replaying a spool twice (a crash between the commit and the removal)
duplicates nothing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from foodvision.io.atomic import json_default

__all__ = ["Spool"]


class Spool:
    """Append-only JSONL file of pending database operations.

    Parameters
    ----------
    path : path-like
        Spool file (its folder is created on the first append).  An existing spool (left by
        an earlier run whose database never came back) is kept and replayed first.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def append(self, ops: list[dict[str, Any]]) -> None:
        """Append operations (dicts with ``op`` and ``rows``) durably."""
        if not ops:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        text = "".join(json.dumps(o, default=json_default, allow_nan=False, separators=(",", ":")) + "\n" for o in ops)
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    def read(self) -> list[dict[str, Any]]:
        """All complete operations, in order (a torn last line is skipped)."""
        if not self.path.exists():
            return []
        out = []
        with open(self.path, encoding="utf-8") as fh:
            for line in fh:
                if not line.endswith("\n"):
                    break
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    break
        return out

    def rows(self) -> int:
        """Decision rows waiting in the spool."""
        return sum(len(o["rows"]) for o in self.read() if o.get("op") == "decisions")

    def __bool__(self) -> bool:
        return self.path.exists() and self.path.stat().st_size > 0

    def clear(self) -> None:
        """Remove the spool (after the database acknowledged all of it)."""
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass
