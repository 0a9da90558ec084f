"""The background writer: decisions reach the database in batches, off the line's critical path.

The line thread only appends to an in-memory queue (:meth:`RecordsWriter.submit`, O(1), never
blocks, never raises for a database problem).  One writer thread wakes every
``flush_interval_s`` (or as soon as ``batch_rows`` rows wait), turns the records into rows and
writes them in one transaction per wake-up with idempotent inserts (``ON CONFLICT DO NOTHING``
on the key ``(run_id, item_id)``).

When the database is down or slow (an error, or a statement past its timeout), the batch goes
to the local :class:`~foodvision.records.spool.Spool` instead and so does everything after it,
in order; the writer retries with a growing back-off (``retry_s`` up to ``retry_max_s``) and,
once the database answers, replays the spool in one transaction, removes it and writes
directly again.  A batch whose commit failed half-way is replayed whole: the keys make the
second insert a no-op, so nothing is lost and nothing is duplicated.

:meth:`RecordsWriter.close` waits (bounded by ``close_timeout_s``) for the last records and a
final catch-up; what the database still has not taken stays in the spool, reported in
:meth:`RecordsWriter.stats` and replayable with ``foodvision records sync``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from foodvision.records.spool import Spool

__all__ = ["RecordsWriter", "write_ops", "sync_spool"]

logger = logging.getLogger(__name__)

#: rows per INSERT statement
_CHUNK = 1000


def _insert(conn: Any, table: Any, rows: list[dict[str, Any]], keys: Sequence[str]) -> None:
    """Idempotent insert of ``rows`` (existing keys are skipped), dialect by dialect."""
    if not rows:
        return
    name = conn.dialect.name
    if name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    elif name == "sqlite":
        from sqlalchemy.dialects.sqlite import insert
    else:  # pragma: no cover - normalize_url admits only these two
        raise ValueError(f"unsupported database dialect {name!r}")
    stmt = insert(table).on_conflict_do_nothing(index_elements=list(keys))
    for i in range(0, len(rows), _CHUNK):
        conn.execute(stmt, rows[i:i + _CHUNK])


def write_ops(engine: Any, ops: Sequence[dict[str, Any]]) -> int:
    """Apply spool-format operations to the database in one transaction; return the decision rows sent.

    Parameters
    ----------
    engine : sqlalchemy.engine.Engine
        A database at the current schema.
    ops : sequence of dict
        ``{"op": "run_start" | "decisions" | "run_end", "rows": [...]}``, applied in order;
        applying them twice changes nothing.
    """
    from sqlalchemy import update

    from foodvision.records.schema import decisions, runs

    n = 0
    with engine.begin() as conn:
        for o in ops:
            kind, rows = o["op"], o["rows"]
            if kind == "run_start":
                _insert(conn, runs, rows, ["run_id"])
            elif kind == "decisions":
                _insert(conn, decisions, rows, ["run_id", "item_id"])
                n += len(rows)
            elif kind == "run_end":
                for r in rows:
                    conn.execute(update(runs).where(runs.c.run_id == r["run_id"])
                                 .values(**{k: v for k, v in r.items() if k != "run_id"}))
            else:
                raise ValueError(f"spool operation {kind!r} unknown: expected run_start, decisions or run_end")
    return n


def sync_spool(db: str, spool_path: str | Path) -> dict[str, Any]:
    """Replay a spool left by a run whose database never came back, then remove it.

    Parameters
    ----------
    db : str
        Database path or URL (:func:`foodvision.records.database.normalize_url`).
    spool_path : path-like
        The run's spool file.

    Returns
    -------
    dict
        ``operations`` and ``decision_rows`` replayed.
    """
    from foodvision.records.database import create_engine, upgrade

    sp = Spool(spool_path)
    if not Path(spool_path).exists():
        raise FileNotFoundError(f"spool '{spool_path}' does not exist")
    ops = sp.read()
    engine = create_engine(db)
    try:
        upgrade(engine)
        n = write_ops(engine, ops)
    finally:
        engine.dispose()
    sp.clear()
    return {"operations": len(ops), "decision_rows": n}


class RecordsWriter:
    """Batching background writer with a local spool.

    Parameters
    ----------
    db : str
        Database path or URL (:func:`foodvision.records.database.normalize_url`).
    spool_path : path-like
        Local spool file (its folder must exist); created only if needed.
    batch_rows : int
        Wake the writer early when this many decision records wait.
    flush_interval_s : float
        Longest time a record waits in memory before a write is attempted, s.
    timeout_s : float
        Connect / statement / lock timeout of the database, s: a slower database counts as down.
    retry_s, retry_max_s : float
        First and longest back-off between attempts to reach a database that is down, s.
    close_timeout_s : float
        How long :meth:`close` keeps trying to empty the spool, s.
    migrate : bool
        Bring the schema to the current version on the first connection (default True).
    """

    def __init__(self, db: str, spool_path: str | Path, *, batch_rows: int = 2000, flush_interval_s: float = 0.5,
                 timeout_s: float = 5.0, retry_s: float = 0.25, retry_max_s: float = 4.0,
                 close_timeout_s: float = 10.0, migrate: bool = True) -> None:
        from foodvision.records.database import normalize_url

        self.url = normalize_url(db)
        for name, v in (("batch_rows", batch_rows), ("flush_interval_s", flush_interval_s), ("timeout_s", timeout_s),
                        ("retry_s", retry_s), ("retry_max_s", retry_max_s)):
            if not float(v) > 0:
                raise ValueError(f"{name} must be > 0, got {v!r}")
        if float(close_timeout_s) < 0:
            raise ValueError(f"close_timeout_s must be >= 0, got {close_timeout_s!r}")
        self.spool = Spool(spool_path)
        self.batch_rows = int(batch_rows)
        self.flush_interval_s = float(flush_interval_s)
        self.timeout_s = float(timeout_s)
        self.retry_s, self.retry_max_s = float(retry_s), float(retry_max_s)
        self.close_timeout_s = float(close_timeout_s)
        self.migrate = bool(migrate)
        self._q: deque[tuple] = deque()
        self._queued_rows = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._prepared = threading.Event()
        self._thread: threading.Thread | None = None
        self._engine = None
        self._ready = False
        self._backoff = self.retry_s
        self._next_try = 0.0
        #: decision rows the database acknowledged (directly or from the spool)
        self.written = 0
        #: decision rows that went through the spool (database down or slow)
        self.spooled = 0
        #: failed database attempts
        self.failures = 0
        self.last_error: str | None = None
        self.run_id: str | None = None
        #: CPU seconds the writer thread used after connecting (its share of the interpreter, for the benchmark)
        self.cpu_seconds = 0.0

    # ------------------------------------------------------------------ line thread
    def start(self) -> RecordsWriter:
        """Start the writer thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="records-writer", daemon=True)
            self._thread.start()
        return self

    def wait_ready(self, timeout: float | None = None) -> bool:
        """Wait (at most ``timeout`` s) until the writer has connected and checked the schema, or failed to;
        True if the database is ready.  Call it before the line starts so that connecting and migrating
        happen before the first block, not during the run."""
        self._prepared.wait(timeout)
        return self._ready

    def submit(self, op: str, payload: Any, convert: Callable[..., dict] | None = None,
               t_ms: int | None = None) -> None:
        """Queue one operation; returns at once.

        ``op`` is ``"run_start"`` / ``"run_end"`` (``payload``: one row dict) or ``"decisions"``
        (``payload``: a sequence of records, turned into rows by ``convert(record, run_id, t_ms)``
        in the writer thread).
        """
        if self._stop.is_set():
            raise RuntimeError("records writer is closed: open a new one for a new run")
        self._q.append((op, payload, convert, t_ms))
        if op == "decisions":
            self._queued_rows += len(payload)
            if self._queued_rows >= self.batch_rows:
                self._wake.set()
        else:
            self._wake.set()

    def close(self) -> dict[str, Any]:
        """Write what is queued, try to empty the spool (bounded), stop the thread; return :meth:`stats`."""
        if self._thread is not None and not self._stop.is_set():
            self._stop.set()
            self._wake.set()
            self._thread.join(self.close_timeout_s + 3 * self.timeout_s + 1.0)
            if self._thread.is_alive():  # pragma: no cover - bounded by the timeouts above
                logger.error("records writer did not stop in time; queued records may be missing from the spool")
        self._stop.set()
        if self._engine is not None:
            self._engine.dispose()
        return self.stats()

    def stats(self) -> dict[str, Any]:
        """``written``, ``spooled``, ``pending`` (rows still in the spool), ``spool`` (its path while it
        exists, else None), ``failures``, ``last_error``, ``writer_cpu_s`` (CPU seconds of the writer thread)."""
        pending = self.spool.rows() if self.spool else 0
        return {"written": self.written, "spooled": self.spooled, "pending": pending,
                "spool": str(self.spool.path) if self.spool else None, "failures": self.failures,
                "last_error": self.last_error, "writer_cpu_s": round(self.cpu_seconds, 4)}

    # ------------------------------------------------------------------ writer thread
    def _run(self) -> None:
        try:
            self._prepare()
        except Exception as exc:  # noqa: BLE001 - down at the start: spool until it answers
            self._down(exc)
        finally:
            self._prepared.set()
        cpu0 = time.thread_time()         # the run's share: connecting and migrating came before
        try:
            self._loop()
        finally:
            self.cpu_seconds = time.thread_time() - cpu0

    def _loop(self) -> None:
        while True:
            self._wake.wait(self.flush_interval_s)
            self._wake.clear()
            stopping = self._stop.is_set()
            self._handle(self._drain())
            if stopping and not self._q:
                break
        deadline = time.monotonic() + self.close_timeout_s
        while self.spool and time.monotonic() < deadline:
            if self._catch_up():
                break
            time.sleep(min(self._backoff, max(0.0, deadline - time.monotonic()), 0.5))

    def _drain(self) -> list[tuple]:
        out = []
        while self._q:
            out.append(self._q.popleft())
        self._queued_rows = 0
        return out

    def _handle(self, items: list[tuple]) -> None:
        ops: list[dict[str, Any]] = []
        for op, payload, convert, t_ms in items:
            if op == "run_start":
                self.run_id = payload["run_id"]
                ops.append({"op": op, "rows": [payload]})
            elif op == "decisions":
                rows = [convert(r, self.run_id, t_ms) for r in payload]
                if ops and ops[-1]["op"] == "decisions":
                    ops[-1]["rows"].extend(rows)
                else:
                    ops.append({"op": op, "rows": rows})
            elif op == "run_end":
                self._commit(ops)                 # everything before it is written or spooled
                ops = [{"op": op, "rows": [{**payload, "records_spooled": self.spooled}]}]
        self._commit(ops)

    def _commit(self, ops: list[dict[str, Any]]) -> None:
        if not ops:
            return
        n = sum(len(o["rows"]) for o in ops if o["op"] == "decisions")
        if self.spool and not self._catch_up():
            self.spool.append(ops)
            self.spooled += n
            return
        try:
            self._write(ops)
            self.written += n
        except Exception as exc:  # noqa: BLE001 - any database failure: spool, the line goes on
            self._down(exc)
            self.spool.append(ops)
            self.spooled += n

    def _catch_up(self) -> bool:
        """Replay the spool if it is time to try; True when it is empty afterwards."""
        if not self.spool:
            return True
        if time.monotonic() < self._next_try:
            return False
        ops = self.spool.read()
        try:
            n = self._write(ops)
        except Exception as exc:  # noqa: BLE001
            self._down(exc)
            return False
        self.spool.clear()
        self.written += n
        self._backoff = self.retry_s
        logger.info("records: database back, %d spooled decision rows written", n)
        return True

    def _down(self, exc: BaseException) -> None:
        self.failures += 1
        self.last_error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        self._next_try = time.monotonic() + self._backoff
        self._backoff = min(self._backoff * 2, self.retry_max_s)
        if self._engine is not None:
            self._engine.dispose()        # drop broken connections
        logger.warning("records: database unavailable (%s), spooling to %s", self.last_error, self.spool.path)

    def _prepare(self) -> None:
        """Connect and bring the schema to the current version (once)."""
        from foodvision.records.database import check_current, create_engine, schema_revision, upgrade
        from foodvision.records.schema import SCHEMA_REVISIONS, SCHEMA_VERSION

        if self._engine is None:
            self._engine = create_engine(self.url, timeout_s=self.timeout_s)
        if not self._ready:
            if self.migrate and schema_revision(self._engine) != SCHEMA_REVISIONS[SCHEMA_VERSION]:
                upgrade(self._engine)
            check_current(self._engine)
            self._ready = True

    def _write(self, ops: list[dict[str, Any]]) -> int:
        self._prepare()
        return write_ops(self._engine, ops)
