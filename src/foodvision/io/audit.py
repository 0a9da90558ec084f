"""Hash-chained JSONL audit logs for reject decisions.

Every record is one JSON object on one line with two added keys:

``prev``
    the SHA-256 (hex) of the previous line's ``hash`` (64 zeros for the first),
``hash``
    SHA-256 over ``prev`` and the canonical JSON of the record (sorted keys,
    no spaces, without the ``hash`` key).

Changing, deleting, inserting or reordering any line breaks the chain at that
line, which :func:`verify_audit_log` reports.  Records are appended with a
single ``write`` + ``flush`` per batch, so a crash of the process loses at most
the batch being written, never earlier lines; a torn last line is reported.
When the records also reach the disk (``fsync``, what a power failure cannot
take back) is the log's ``fsync`` policy: after every batch (``"each"``), from a
background thread off the writer's path (``"background"``), or only at
:meth:`AuditLog.flush` and :meth:`AuditLog.close` (``"close"``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foodvision.io.atomic import json_default

__all__ = ["AuditLog", "AuditVerification", "verify_audit_log", "GENESIS", "FSYNC_POLICIES"]

GENESIS = "0" * 64

#: The values of ``AuditLog(fsync=...)``.
FSYNC_POLICIES: tuple[str, ...] = ("each", "background", "close")

_log = logging.getLogger(__name__)


def _canonical(record: dict[str, Any]) -> str:
    return json.dumps(record, sort_keys=True, separators=(",", ":"), default=json_default, allow_nan=False)


def _digest(prev: str, body: dict[str, Any]) -> str:
    return hashlib.sha256((prev + _canonical(body)).encode("utf-8")).hexdigest()


def _fsync_policy(fsync: bool | str) -> str:
    if fsync is True:
        return "each"
    if fsync is False:
        return "close"
    if isinstance(fsync, str) and fsync in FSYNC_POLICIES:
        return fsync
    raise ValueError(f"fsync must be one of {FSYNC_POLICIES} (or True = 'each', False = 'close'), got {fsync!r}")


class _BackgroundSync:
    """fsync one file from a daemon thread when asked (requests coalesce).

    The thread holds its own descriptor of the file: ``fsync`` applies to the
    file, not to the descriptor, so the writer's records written (to the
    operating system) before a request are durable once it has been served.
    """

    def __init__(self, path: Path) -> None:
        self._fd = os.open(str(path), os.O_WRONLY | os.O_APPEND)
        self._event = threading.Event()
        self._stop = False
        self.syncs = 0
        self._thread = threading.Thread(target=self._run, name="audit-fsync", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            self._event.wait()
            self._event.clear()
            os.fsync(self._fd)
            self.syncs += 1
            if self._stop:
                return

    def request(self) -> None:
        self._event.set()

    def close(self) -> None:
        """Stop the thread after one last fsync; wait for it."""
        self._stop = True
        self._event.set()
        self._thread.join()
        os.close(self._fd)


class AuditLog:
    """Append-only hash-chained JSONL log.

    Parameters
    ----------
    path : path-like
        Log file.  An existing log is verified and continued (its last hash
        becomes the chain head); a broken existing log raises ``ValueError``
        rather than being silently extended.
    fsync : {"each", "background", "close"} or bool
        When written records are made durable with ``fsync`` (they reach the
        operating system at every append in all cases, so a crash of the
        process never loses them; ``fsync`` guards against a power failure):

        ``"each"`` (default, also ``True``)
            after every :meth:`append` / :meth:`extend`, before it returns;
        ``"background"``
            by a background thread, whenever :meth:`request_sync` is called
            (requests coalesce; the caller never waits for the disk: a real-time
            writer asks every few batches, which bounds what a power failure can
            take to those batches);
        ``"close"`` (also ``False``)
            only at :meth:`flush` and :meth:`close` (throughput tests, logs
            that are rewritten on failure anyway).

        :meth:`flush` and :meth:`close` fsync synchronously under every policy.

    Attributes
    ----------
    sync_mode : str
        The fsync policy, one of :data:`FSYNC_POLICIES`.
    fsync : bool
        True under ``"each"`` (the meaning of the former boolean option).
    head : str
        Hash of the last record (the chain head).
    count : int
        Records in the log, those of earlier runs appended to it included.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "audit.jsonl"
    >>> with AuditLog(p) as log:
    ...     _ = log.append({"tick": 1, "decision": "reject"})
    >>> verify_audit_log(p).ok
    True
    >>> with AuditLog(p, fsync="background") as log:
    ...     _ = log.extend([{"tick": 2}, {"tick": 3}])
    ...     log.request_sync()         # durable soon, without waiting here
    >>> verify_audit_log(p).n_records
    3
    """

    def __init__(self, path: str | os.PathLike, *, fsync: bool | str = "each") -> None:
        self.path = Path(path)
        self.sync_mode = _fsync_policy(fsync)
        self.fsync = self.sync_mode == "each"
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
        self._background = _BackgroundSync(self.path) if self.sync_mode == "background" else None
        _log.debug("audit log %s opened (%d records, fsync=%s)", self.path, self.count, self.sync_mode)

    @property
    def background_syncs(self) -> int:
        """fsyncs done by the background thread so far (0 unless ``fsync="background"``)."""
        return 0 if self._background is None else self._background.syncs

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
            if self.sync_mode == "each":
                os.fsync(self._fh.fileno())
        self.head = head
        self.count += len(lines)
        return hashes

    def request_sync(self) -> None:
        """Ask for the records written so far to be made durable, without waiting.

        Under ``fsync="background"`` this wakes the background thread; under
        ``"each"`` they already are; under ``"close"`` nothing happens until
        :meth:`flush` or :meth:`close` (the policy the log was opened with).
        """
        if self._background is not None and not self._fh.closed:
            self._background.request()

    def flush(self) -> None:
        """Write and fsync everything appended so far (waits for the disk)."""
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Flush, fsync, stop the background thread (if any) and close the file."""
        if not self._fh.closed:
            self.flush()
            if self._background is not None:
                self._background.close()
            self._fh.close()
            _log.debug("audit log %s closed (%d records)", self.path, self.count)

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
                                         "'prev' does not match the previous record's hash "
                                         "(line removed, inserted or reordered)")
            h = body.pop("hash")
            if _digest(prev, body) != h:
                return AuditVerification(False, n, prev, lineno,
                                         "hash does not match the record's content (record altered)")
            prev = h
            n += 1
    return AuditVerification(True, n, prev)
