"""Hash-chained JSONL audit logs for reject decisions.

Every record is one JSON object on one line with two added keys:

``prev``
    the SHA-256 (hex) of the previous line's ``hash`` (64 zeros for the first),
``hash``
    SHA-256 over ``prev`` and the canonical JSON of the record (sorted keys,
    no spaces, without the ``hash`` key).

Changing, deleting, inserting or reordering any line breaks the chain at that
line, which :func:`verify_audit_log` reports.  Records are appended with a
single ``write`` + ``flush`` + ``fsync`` per batch, so a crash loses at most
the batch being written, never earlier lines; a torn last line is reported.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foodvision.io.atomic import json_default

__all__ = ["AuditLog", "AuditVerification", "verify_audit_log", "GENESIS"]

GENESIS = "0" * 64


def _canonical(record: dict[str, Any]) -> str:
    return json.dumps(record, sort_keys=True, separators=(",", ":"), default=json_default, allow_nan=False)


def _digest(prev: str, body: dict[str, Any]) -> str:
    return hashlib.sha256((prev + _canonical(body)).encode("utf-8")).hexdigest()


class AuditLog:
    """Append-only hash-chained JSONL log.

    Parameters
    ----------
    path : path-like
        Log file.  An existing log is verified and continued (its last hash
        becomes the chain head); a broken existing log raises ``ValueError``
        rather than being silently extended.
    fsync : bool
        fsync after every append (default True).  Turn off only for
        throughput tests; :meth:`flush` still syncs.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "audit.jsonl"
    >>> with AuditLog(p) as log:
    ...     _ = log.append({"tick": 1, "decision": "reject"})
    >>> verify_audit_log(p).ok
    True
    """

    def __init__(self, path: str | os.PathLike, *, fsync: bool = True) -> None:
        self.path = Path(path)
        self.fsync = fsync
        self.head = GENESIS
        self.count = 0
        if self.path.exists() and self.path.stat().st_size > 0:
            check = verify_audit_log(self.path)
            if not check.ok:
                raise ValueError(f"existing audit log '{self.path}' is broken at line {check.first_bad_line}: "
                                 f"{check.reason}; move it aside before logging again")
            self.head = check.head
            self.count = check.n_records
        self._fh = open(self.path, "a", encoding="utf-8")

    def append(self, record: dict[str, Any]) -> str:
        """Append one record (a JSON-serialisable dict); return its hash."""
        return self.extend([record])[-1]

    def extend(self, records: list[dict[str, Any]]) -> list[str]:
        """Append several records with one write; return their hashes."""
        lines, hashes = [], []
        head = self.head
        for rec in records:
            if not isinstance(rec, dict):
                raise TypeError(f"audit record must be a dict, got {type(rec).__name__}")
            if "hash" in rec or "prev" in rec:
                raise ValueError("audit record must not carry its own 'hash' or 'prev' keys")
            body = dict(rec)
            body["prev"] = head
            h = _digest(head, body)
            body["hash"] = h
            lines.append(_canonical(body) + "\n")
            hashes.append(h)
            head = h
        if lines:
            self._fh.write("".join(lines))
            self._fh.flush()
            if self.fsync:
                os.fsync(self._fh.fileno())
        self.head = head
        self.count += len(lines)
        return hashes

    def flush(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            self._fh.close()

    def __enter__(self) -> AuditLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class AuditVerification:
    """Result of :func:`verify_audit_log`."""

    ok: bool
    n_records: int
    head: str
    first_bad_line: int | None = None
    reason: str = ""
    errors: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "records": self.n_records, "head": self.head,
                "first_bad_line": self.first_bad_line, "reason": self.reason}


def verify_audit_log(path: str | os.PathLike) -> AuditVerification:
    """Check the hash chain of an audit log line by line.

    Returns an :class:`AuditVerification`; ``first_bad_line`` is 1-based.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"audit log '{path}' does not exist")
    prev = GENESIS
    n = 0
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            if not line.endswith("\n"):
                return AuditVerification(False, n, prev, lineno, "last line is incomplete (torn write)")
            try:
                body = json.loads(line)
            except json.JSONDecodeError as exc:
                return AuditVerification(False, n, prev, lineno, f"not valid JSON ({exc.msg})")
            if not isinstance(body, dict) or "hash" not in body or "prev" not in body:
                return AuditVerification(False, n, prev, lineno, "record lacks 'hash' or 'prev'")
            if body["prev"] != prev:
                return AuditVerification(False, n, prev, lineno,
                                         "'prev' does not match the previous record's hash (line removed, inserted or reordered)")
            h = body.pop("hash")
            if _digest(prev, body) != h:
                return AuditVerification(False, n, prev, lineno, "hash does not match the record's content (record altered)")
            prev = h
            n += 1
    return AuditVerification(True, n, prev)
