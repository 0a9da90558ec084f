"""Signed, hash-chained JSONL audit logs for reject decisions.

Every record is one JSON object on one line with added keys:

``prev``
    the SHA-256 (hex) of the previous line's ``hash`` (64 zeros for the first),
``hash``
    SHA-256 over ``prev`` and the canonical JSON of the record (sorted keys,
    no spaces, without the ``hash`` and ``sig`` keys),
``sig`` (the last record of every batch, and every run marker)
    the Ed25519 signature of ``hash`` by the writer's key
    (:mod:`foodvision.io.signing`).  A signature over a record's hash covers,
    through the chain, every record before it.

Every run of a writer opens with a signed **run-start** record
(``{"_audit": "run-start", ...}``: the writer's public key and fingerprint,
pid, host, start time, the records and chain head it found, whether the run
before it ended) and closes with a signed **run-end** record (the records of
the run, of the log, and the chain head they end at).  So an edited and
re-chained record fails its signature check, a cut tail lacks its run end, and
an empty file is not a log; :func:`verify_audit_log` says which line.  A log of
a killed writer ends without a run end: the next run's run-start records that
(``"previous_run": "interrupted"``) and signs everything before it.

Records are appended with a single ``write`` + ``flush`` per batch, so a crash
of the process loses at most the batch being written, never earlier lines; a
torn last line is reported.  When the records also reach the disk (``fsync``,
what a power failure cannot take back) is the log's ``fsync`` policy: after
every batch (``"each"``), from a background thread off the writer's path
(``"background"``), or only at :meth:`AuditLog.flush` and :meth:`AuditLog.close`
(``"close"``).  One process writes a log at a time (:class:`~foodvision.io.lock.WriterLock`
on ``LOG.lock``); what is and is not protected is in ``docs/reliability.md``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foodvision.io.atomic import json_default

__all__ = ["AuditLog", "AuditVerification", "verify_audit_log", "GENESIS", "FSYNC_POLICIES", "public_key_file",
           "move_aside", "MARKER", "open_audit_log", "data_records",
           "AuditVerificationError"]

GENESIS = "0" * 64

#: The values of ``AuditLog(fsync=...)``.
FSYNC_POLICIES: tuple[str, ...] = ("each", "background", "close")

#: Key of the run markers (``"run-start"``, ``"run-end"``); data records never carry it.
MARKER = "_audit"

_SIG_DOMAIN = b"foodvision-audit-v1\n"

_log = logging.getLogger(__name__)


class AuditVerificationError(RuntimeError):
    """A run's audit log does not verify after the run (its command exits non-zero)."""


def _canonical(record: dict[str, Any]) -> str:
    return json.dumps(record, sort_keys=True, separators=(",", ":"), default=json_default, allow_nan=False)


def _digest(prev: str, body: dict[str, Any]) -> str:
    return hashlib.sha256((prev + _canonical(body)).encode("utf-8")).hexdigest()


def _sig_message(h: str) -> bytes:
    return _SIG_DOMAIN + h.encode("ascii")


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def data_records(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The data records of the log at ``path``, in order, without the run markers and without the
    chain and signature keys (``hash``, ``prev``, ``sig``): what the runs logged, comparable between
    runs (two runs of the same input give the same data records; their markers name the process,
    host and times).  Does not verify the log (:func:`verify_audit_log` does)."""
    out = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            r = json.loads(line)
            if MARKER not in r:
                out.append({k: v for k, v in r.items() if k not in ("hash", "prev", "sig")})
    return out


def public_key_file(path: str | os.PathLike) -> Path:
    """The public key file written beside a signed log: ``LOG.pub``."""
    p = Path(path)
    return p.with_name(p.name + ".pub")


def move_aside(path: str | os.PathLike) -> Path:
    """Rename ``path`` (and its ``.pub``) to the first free ``PATH.old-NNN``; return the new name.

    What ``--force`` does to an existing log: its records are kept, under another name.
    """
    p = Path(path)
    n = 1
    while True:
        dest = p.with_name(f"{p.name}.old-{n:03d}")
        if not dest.exists():
            try:
                os.link(p, dest)        # never replaces an existing file
                os.unlink(p)
            except FileExistsError:
                n += 1
                continue
            except OSError:             # no hard links on this file system: a rename (the name was free)
                os.rename(p, dest)
            pub = public_key_file(p)
            if pub.exists():
                os.replace(pub, public_key_file(dest))
            _log.warning("moved the existing log '%s' aside to '%s'", p, dest)
            return dest
        n += 1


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
    """Append-only, signed, hash-chained JSONL log, one writer at a time.

    Parameters
    ----------
    path : path-like
        Log file.  An existing log is verified and continued with a new run
        (its records are kept; its last hash becomes the chain head); a broken
        existing log raises ``ValueError`` rather than being silently extended
        (move it aside with :func:`move_aside`).  An existing empty file is
        taken as a new log.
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
            only at :meth:`flush` and :meth:`close`.

        :meth:`flush` and :meth:`close` fsync synchronously under every policy.
    key : "default", path-like, Ed25519PrivateKey or None
        Signing key: ``"default"`` (default) the key file of
        :func:`foodvision.io.signing.default_key_path` (``$FOODVISION_KEY`` or
        ``~/.config/foodvision/signing.key``, created 0600 on first use), a key
        file, a key object, or None for an unsigned log without run markers
        (the format before signing; :func:`verify_audit_log` accepts it only
        with ``allow_unsigned``).
    run_info : dict, optional
        JSON-serialisable facts recorded in the signed run-start record (the
        command, the model's signer, ...).
    lock : bool or WriterLock
        Hold ``LOG.lock`` while open (default): a second writer gets
        :class:`foodvision.io.lock.LockedError` naming this one.  A
        :class:`~foodvision.io.lock.WriterLock` of ``path`` already held by the
        caller is taken over (released at :meth:`close`).

    Attributes
    ----------
    sync_mode : str
        The fsync policy, one of :data:`FSYNC_POLICIES`.
    fsync : bool
        True under ``"each"`` (the meaning of the former boolean option).
    head : str
        Hash of the last record (the chain head).
    count : int
        Data records in the log (run markers not counted), those of earlier runs included.
    run_records : int
        Data records appended by this run.
    signer : str or None
        Fingerprint of the signing key (None for an unsigned log).
    previous_run : str or None
        What the run before this one left: ``"ended"``, ``"interrupted"`` (no run
        end: its writer was killed), ``"unsigned"`` (a log of the former format) or
        None (new log).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    >>> key = Ed25519PrivateKey.generate()
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "audit.jsonl"
    >>> with AuditLog(p, key=key) as log:
    ...     _ = log.append({"tick": 1, "decision": "reject"})
    >>> verify_audit_log(p).ok
    True
    >>> with AuditLog(p, fsync="background", key=key) as log:
    ...     _ = log.extend([{"tick": 2}, {"tick": 3}])
    ...     log.request_sync()         # durable soon, without waiting here
    >>> verify_audit_log(p).n_records
    3
    """

    def __init__(self, path: str | os.PathLike, *, fsync: bool | str = "each", key: Any = "default",
                 run_info: dict[str, Any] | None = None, lock: Any = True) -> None:
        from foodvision.io import signing
        from foodvision.io.lock import WriterLock

        self.path = Path(path)
        self.sync_mode = _fsync_policy(fsync)
        self.fsync = self.sync_mode == "each"
        self.head = GENESIS
        self.count = 0
        self.run_records = 0
        self.previous_run: str | None = None
        self.moved_aside: Path | None = None
        self._key, self.key_path = signing.resolve_key(key)
        self._pub = signing.public_key_hex(self._key) if self._key is not None else None
        self.signer = signing.fingerprint(self._pub) if self._pub else None
        self._fh = None
        self._background = None
        if isinstance(lock, WriterLock):        # taken by the caller (open_audit_log), released at close
            self._lock = lock
        else:
            self._lock = WriterLock(self.path, "audit log") if lock else None
            if self._lock is not None:
                self._lock.acquire()
        try:
            self._open(run_info)
        except BaseException:
            if self._lock is not None:
                self._lock.release()
            raise
        _log.debug("audit log %s opened (%d records, fsync=%s, signer %s)", self.path, self.count, self.sync_mode,
                   self.signer)

    def _open(self, run_info: dict[str, Any] | None) -> None:
        from foodvision.io import signing

        runs = 0
        if self.path.exists() and self.path.stat().st_size > 0:
            check = verify_audit_log(self.path, live=True, allow_unsigned=True, public_keys=[])
            if not check.ok:
                raise ValueError(f"existing audit log '{self.path}' is broken at line {check.first_bad_line}: "
                                 f"{check.reason}; move it aside before logging again")
            if self._key is None and check.signed:
                raise ValueError(f"audit log '{self.path}' is signed: continue it with a signing key (key=None "
                                 "would append unsigned records to it)")
            self.head = check.head
            self.count = check.n_records
            runs = check.runs
            self.previous_run = ("unsigned" if not check.signed else "ended" if check.ended else "interrupted")
        self._fh = open(self.path, "a", encoding="utf-8")
        if self._key is not None:
            signing.write_public_key(self._key, public_key_file(self.path))
            start = {MARKER: "run-start", "run": runs + 1, "public_key": self._pub, "signer": self.signer,
                     "pid": os.getpid(), "host": socket.gethostname(), "started": _now(),
                     "records_before": self.count, "head_before": self.head, "previous_run": self.previous_run,
                     "info": run_info or {}}
            if self._lock is not None and self._lock.stale:
                start["stale_lock_taken_over"] = self._lock.stale
            self._write([start], marker=True)
            self._run = runs + 1
        self._background = _BackgroundSync(self.path) if self.sync_mode == "background" else None

    @property
    def background_syncs(self) -> int:
        """fsyncs done by the background thread so far (0 unless ``fsync="background"``)."""
        return 0 if self._background is None else self._background.syncs

    def append(self, record: dict[str, Any]) -> str:
        """Append one record (a JSON-serialisable dict); return its hash."""
        return self.extend([record])[-1]

    def extend(self, records: list[dict[str, Any]]) -> list[str]:
        """Append several records with one write (the last one signed); return their hashes."""
        for rec in records:
            if not isinstance(rec, dict):
                raise TypeError(f"audit record must be a dict, got {type(rec).__name__}")
            if "hash" in rec or "prev" in rec or "sig" in rec or MARKER in rec:
                raise ValueError(f"audit record must not carry its own 'hash', 'prev', 'sig' or {MARKER!r} keys")
        hashes = self._write(records)
        self.count += len(hashes)
        self.run_records += len(hashes)
        return hashes

    def _write(self, records: list[dict[str, Any]], marker: bool = False) -> list[str]:
        if self._fh is None or self._fh.closed:
            raise ValueError(f"audit log '{self.path}' is closed")
        lines, hashes = [], []
        head = self.head
        for i, rec in enumerate(records):
            body = dict(rec)
            body["prev"] = head
            h = _digest(head, body)
            body["hash"] = h
            if self._key is not None and (marker or i == len(records) - 1):
                body["sig"] = self._key.sign(_sig_message(h)).hex()
            lines.append(_canonical(body) + "\n")
            hashes.append(h)
            head = h
        if lines:
            self._fh.write("".join(lines))
            self._fh.flush()
            if self.sync_mode == "each":
                os.fsync(self._fh.fileno())
        self.head = head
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

    def close(self, status: str = "ok") -> None:
        """Append the signed run end, flush, fsync, stop the background thread, close the file, release the lock.

        Parameters
        ----------
        status : str
            How the run ended, recorded in the run end (``"ok"``, or the error that stopped it).
        """
        if self._fh is not None and not self._fh.closed:
            if self._key is not None:
                self._write([{MARKER: "run-end", "run": self._run, "records": self.run_records,
                              "records_total": self.count, "head": self.head, "ended": _now(),
                              "status": str(status)[:500]}], marker=True)
            self.flush()
            if self._background is not None:
                self._background.close()
            self._fh.close()
            _log.debug("audit log %s closed (%d records)", self.path, self.count)
        if self._lock is not None:
            self._lock.release()

    def __enter__(self) -> AuditLog:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close("ok" if exc_type is None else f"error: {exc_type.__name__}: {exc}")


def open_audit_log(path: str | os.PathLike, *, existing: str = "append", force: bool = False,
                   fsync: bool | str = "each", key: Any = "default",
                   run_info: dict[str, Any] | None = None) -> AuditLog:
    """Open the audit log of a run: lock it first, then deal with what is there, never deleting a record.

    Parameters
    ----------
    path : path-like
        The log; its folder must exist.
    existing : {"append", "refuse"}
        What an existing non-empty log gets: ``"append"`` continues it with a
        new run (a rerun after a killed run keeps every earlier record);
        ``"refuse"`` raises :class:`FileExistsError` for any existing file
        (an empty one too) unless ``force``, which moves it aside
        (:func:`move_aside`).  In ``"append"`` mode an empty file is a new log.  A broken existing log (torn tail
        of a power failure, an edited line) is moved aside under ``force`` and
        refused without it, in both modes.
    force : bool
    fsync, key, run_info
        As :class:`AuditLog`.

    Returns
    -------
    AuditLog
        Open, holding ``LOG.lock``; ``moved_aside`` names the old log if one was moved.

    Raises
    ------
    foodvision.io.lock.LockedError
        Another live process writes the log (the message names it).
    FileExistsError, ValueError
        As described above.
    """
    from foodvision.io.lock import WriterLock

    if existing not in ("append", "refuse"):
        raise ValueError(f"existing must be 'append' or 'refuse', got {existing!r}")
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"folder '{path.parent}' for the audit log '{path.name}' does not exist: create it")
    lock = WriterLock(path, "audit log").acquire()
    moved = None
    try:
        if path.exists() and (path.stat().st_size > 0 or existing == "refuse"):
            check = (verify_audit_log(path, live=True, allow_unsigned=True, public_keys=[])
                     if path.stat().st_size > 0 else None)
            if check is None or not check.ok or existing == "refuse":
                if not force:
                    if check is not None and not check.ok:
                        raise ValueError(f"existing audit log '{path}' is broken at line {check.first_bad_line}: "
                                         f"{check.reason}; pass --force to move it aside (it is kept) and start a "
                                         "new one")
                    raise FileExistsError(f"audit log '{path}' exists: pass --force to move it aside (it is kept "
                                          "as PATH.old-NNN) and start a new one, or choose another path")
                moved = move_aside(path)
        log = AuditLog(path, fsync=fsync, key=key, run_info=run_info, lock=lock)
    except BaseException:
        lock.release()
        raise
    log.moved_aside = moved
    return log


@dataclass
class AuditVerification:
    """Result of :func:`verify_audit_log`.

    ``n_records`` counts data records (run markers not included); ``first_bad_line`` is 1-based.
    """

    ok: bool
    n_records: int
    head: str
    first_bad_line: int | None = None
    reason: str = ""
    errors: list[str] = field(default_factory=list)
    #: every run of the log has a signed run start (False: a log of the unsigned format, or part of one)
    signed: bool = False
    #: the last run has its signed run end
    ended: bool = False
    runs: int = 0
    lines: int = 0
    #: fingerprints of the keys that signed the runs
    signers: list[str] = field(default_factory=list)
    #: where the public keys came from: "given" (trusted), "beside" (LOG.pub), "embedded" (the run starts)
    key_source: str | None = None
    #: data records after the last signature (a live or killed run's tail; not authenticated)
    unsigned_tail: int = 0
    #: chain head at the last run end (the head of the run's last data record), else ``head``
    data_head: str = GENESIS
    warnings: list[str] = field(default_factory=list)

    @property
    def trusted(self) -> bool:
        """Signatures checked against keys given by the verifier (not read from beside or inside the log)."""
        return self.ok and self.signed and self.key_source == "given"

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "records": self.n_records, "head": self.head,
                "first_bad_line": self.first_bad_line, "reason": self.reason, "signed": self.signed,
                "ended": self.ended, "runs": self.runs, "lines": self.lines, "signers": self.signers,
                "key_source": self.key_source, "trusted": self.trusted, "unsigned_tail": self.unsigned_tail,
                "data_head": self.data_head, "warnings": self.warnings}


def verify_audit_log(path: str | os.PathLike, *, public_keys: list[str] | None = None, live: bool = False,
                     allow_unsigned: bool = False) -> AuditVerification:
    """Check the hash chain, the signatures and the run markers of an audit log.

    Parameters
    ----------
    path : path-like
        The log.
    public_keys : list of str, optional
        Trusted public keys (hex, :func:`foodvision.io.signing.read_public_keys`):
        every run must be signed by one of them.  Default: the keys of
        ``LOG.pub`` beside the log, else those in the run starts, which only
        proves that the log is consistent with itself (``key_source`` says
        which; ``trusted`` is True only for given keys).  An empty list: the
        keys in the run starts.
    live : bool
        The log is still being written: a last run without its run end is not
        an error (its records after the last signature are counted in
        ``unsigned_tail``).
    allow_unsigned : bool
        Accept a log of the unsigned format (chain checked, no signatures) or
        an unsigned part of one; otherwise that fails.

    Returns
    -------
    AuditVerification
        ``ok`` False with ``first_bad_line`` and ``reason`` at the first
        problem: a torn or non-JSON line, a broken chain (line altered, removed,
        inserted, reordered), a signature that does not verify (a record edited
        and the chain recomputed), a run signed by an untrusted key, run
        markers that disagree with the records, a missing run end (truncated
        log, killed or live run), an empty file.
    """
    from foodvision.io import signing

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"audit log '{path}' does not exist")
    key_source = None
    trusted: set[str] | None = None
    if public_keys:
        trusted, key_source = {k.lower() for k in public_keys}, "given"
    elif public_keys is None and public_key_file(path).is_file():
        try:
            trusted, key_source = set(signing.read_public_keys(public_key_file(path))), "beside"
        except (signing.KeyFileError, OSError) as exc:
            return AuditVerification(False, 0, GENESIS, 1, f"public key file beside the log is unusable: {exc}")
    prev = GENESIS
    n = 0
    runs = 0
    signers: list[str] = []
    warnings: list[str] = []
    run_key: str | None = None        # public key of the open run (None: no run open)
    run_line = 0
    run_records = 0
    unsigned_tail = 0                 # data records since the last verified signature
    unsigned_lines = 0                # data records outside any run (unsigned format)
    ended = False
    data_head = GENESIS
    lineno = 0

    def fail(line: int, reason: str) -> AuditVerification:
        return AuditVerification(False, n, prev, line, reason, signed=runs > 0 and not unsigned_lines, ended=False,
                                 runs=runs, lines=lineno, signers=signers, key_source=key_source,
                                 unsigned_tail=unsigned_tail, data_head=prev, warnings=warnings)

    with open(path, "rb") as fh:
        for lineno, raw in enumerate(fh, start=1):
            if not raw.endswith(b"\n"):
                return fail(lineno, "last line is incomplete (torn write)")
            try:
                body = json.loads(raw.decode("utf-8"))
            except UnicodeDecodeError as exc:  # a binary or foreign file
                return fail(lineno, f"byte {exc.start} of the line is not UTF-8 text ({exc.reason}): this is not "
                                    "an audit log (JSON lines written by foodvision)")
            except json.JSONDecodeError as exc:
                first = "; this is not an audit log (JSON lines written by foodvision)" if lineno == 1 else ""
                return fail(lineno, f"not valid JSON ({exc.msg}){first}")
            if not isinstance(body, dict) or "hash" not in body or "prev" not in body:
                return fail(lineno, "record lacks 'hash' or 'prev'")
            if body["prev"] != prev:
                return fail(lineno, "'prev' does not match the previous record's hash "
                                    "(line removed, inserted or reordered)")
            h = body.pop("hash")
            sig = body.pop("sig", None)
            if _digest(prev, body) != h:
                return fail(lineno, "hash does not match the record's content (record altered)")
            kind = body.get(MARKER)
            if kind == "run-start":
                pub = body.get("public_key")
                if not isinstance(pub, str) or not isinstance(sig, str):
                    return fail(lineno, "run start without a public key or a signature")
                if not signing.verify_signature(pub, sig, _sig_message(h)):
                    return fail(lineno, "run start's signature does not verify (record forged)")
                if trusted is not None and pub.lower() not in trusted:
                    src = "the trusted keys given" if key_source == "given" else "the key file beside the log"
                    return fail(lineno, f"run {runs + 1} is signed by key {signing.fingerprint(pub)}, not by "
                                        f"{src} (re-signed with another key?)")
                if body.get("records_before") != n or body.get("head_before") != prev:
                    return fail(lineno, "run start disagrees with the records before it (count or head)")
                if run_key is not None:
                    if body.get("previous_run") != "interrupted":
                        return fail(lineno, f"run started at line {run_line} has no run end, and the next run "
                                            "start does not say it was interrupted (run end removed)")
                    warnings.append(f"run {runs} (line {run_line}) was interrupted (no run end; its writer was "
                                    f"killed?): {unsigned_tail} of its records after its last signature are "
                                    f"signed only by the next run start (line {lineno})")
                runs += 1
                fp = signing.fingerprint(pub)
                if fp not in signers:
                    signers.append(fp)
                run_key, run_line, run_records, unsigned_tail, ended = pub, lineno, 0, 0, False
            elif kind == "run-end":
                if run_key is None:
                    return fail(lineno, "run end outside a run")
                if not isinstance(sig, str) or not signing.verify_signature(run_key, sig, _sig_message(h)):
                    return fail(lineno, "run end's signature does not verify (record altered and re-chained?)")
                if body.get("records") != run_records or body.get("records_total") != n or body.get("head") != prev:
                    return fail(lineno, "run end disagrees with the records of its run (count or head)")
                data_head = prev
                run_key, unsigned_tail, ended = None, 0, True
            elif kind is not None:
                return fail(lineno, f"unknown run marker {kind!r}")
            else:
                n += 1
                if run_key is None:
                    if sig is not None:
                        return fail(lineno, "signed record outside a run (its run start was removed)")
                    if ended or runs:
                        return fail(lineno, "record after a run end, outside any run (appended without a run start)")
                    unsigned_lines += 1
                else:
                    run_records += 1
                    if sig is None:
                        unsigned_tail += 1
                    elif signing.verify_signature(run_key, sig, _sig_message(h)):
                        unsigned_tail = 0
                    else:
                        return fail(lineno, "signature does not verify: the record, or one before it since the "
                                            "last signature, was altered and the chain recomputed")
            prev = h
    res = AuditVerification(True, n, prev, signed=runs > 0 and not unsigned_lines, ended=ended, runs=runs,
                            lines=lineno, signers=signers, key_source=key_source if runs else None,
                            unsigned_tail=unsigned_tail, data_head=data_head if ended else prev, warnings=warnings)
    if lineno == 0:
        res.ok, res.first_bad_line, res.reason = False, 1, "empty log: no run start (not a log, or emptied)"
    elif unsigned_lines and not allow_unsigned:
        res.ok, res.first_bad_line = False, 1
        res.reason = (f"unsigned log ({unsigned_lines} records in the format before signing): its chain is intact "
                      "but anyone could have recomputed it; pass --allow-unsigned to accept it")
    elif unsigned_lines:
        warnings.append(f"{unsigned_lines} unsigned records (format before signing): chain checked, not signatures")
    if res.ok and runs and not ended:
        if live:
            warnings.append(f"run {runs} (line {run_line}) is live or was killed: {unsigned_tail} records after "
                            "its last signature are not authenticated yet")
        else:
            res.ok, res.first_bad_line = False, lineno + 1
            res.reason = (f"run {runs} (started at line {run_line}) has no run end after line {lineno}: the log "
                          "was cut, or its writer was killed or is still writing (pass --live for a running log)")
    return res
