"""The results-database writer in a child process: the line's process only pickles decisions onto a pipe.

:class:`RecordsProcess` is what ``walnut sort --db`` and ``rig inspect --db`` use: a
:class:`~foodvision.io.sidecar.ProcessObserver` (``lossy=False``: every event is kept, in
order) running a :class:`~foodvision.records.observer.RecordsObserver` in a child process.
The child connects and checks the schema before :class:`RecordsProcess` returns (a bad
``--db`` is an error before the run); during the run the child's reader takes the pipe
into the writer's in-memory queue, and the writer thread batches, writes and, when the
database is down or slow, spools (``RUN/records-spool.jsonl``) exactly as in-process.  The
pipe (1 MiB) fills only if the child gets no CPU; then the frames wait, in order, in the
line's memory and go at the next events or at :meth:`RecordsProcess.close` (nothing is
lost, the line's thread never blocks).  :meth:`RecordsProcess.close` returns the counts of
:meth:`RecordsObserver.close <foodvision.records.observer.RecordsObserver.close>`; if the
child died, they are rebuilt from what the line sent and the spool on disk, with
``last_error`` saying so.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from foodvision.io.sidecar import ProcessObserver
from foodvision.records.observer import RecordsObserver

__all__ = ["RecordsProcess"]


class RecordsProcess(ProcessObserver):
    """A :class:`~foodvision.records.observer.RecordsObserver` in a child process.

    Parameters
    ----------
    db : str
        Database path or URL.
    spool_path : path-like
        Local spool of the run.
    audit : foodvision.io.audit.AuditLog, optional
        The run's audit log (it stays in the line's process): its head at ``run_end`` is sent
        with the end of the run.  May be set after construction (``obj.audit = log``).
    preload : sequence of str
        Modules of the decision objects the child will unpickle (``foodvision.sorter.decision``
        for the walnut line).
    **kwargs
        Passed to :class:`~foodvision.records.observer.RecordsObserver` (``line_id``, ``lot_id``,
        ``product_code``, hashes, paths, writer settings); picklable.

    Raises
    ------
    ValueError, ImportError
        From the child, when it cannot build the observer (a bad URL, a missing driver).
    """

    def __init__(self, db: str, spool_path: str | Path, *, audit: Any = None, preload: tuple[str, ...] = (),
                 **kwargs: Any) -> None:
        w = {k: kwargs[k] for k in ("close_timeout_s", "timeout_s") if k in kwargs}
        # the writer's own bound on its close (RecordsWriter.close) and some slack
        bound = float(w.get("close_timeout_s", 10.0)) + 3 * float(w.get("timeout_s", 5.0)) + 10.0
        self.db, self.spool_path = str(db), Path(spool_path)
        self.audit = audit
        self.decisions_seen = 0
        super().__init__(RecordsObserver, (str(db), str(spool_path)), kwargs, lossy=False,
                         name="foodvision-records", preload=preload, start_timeout_s=60.0 + bound,
                         close_timeout_s=bound)

    def decisions(self, records) -> None:  # noqa: D102
        self.decisions_seen += len(records)
        super().decisions(records)

    def run_end(self, summary: dict[str, Any]) -> None:  # noqa: D102
        head = getattr(self.audit, "head", None)
        self._event("run_end", (summary,), {"audit_head": head} if head else None)

    def close(self, timeout: float | None = None) -> dict[str, Any]:
        """Finish writing (bounded) and return ``db``, ``run_id``, ``decisions``, ``written``, ``spooled``,
        ``pending``, ``spool``, ``failures``, ``last_error``, ``writer_cpu_s``."""
        res = super().close(timeout)
        if res is not None:
            return res
        from foodvision.records.database import redact
        from foodvision.records.spool import Spool

        sp = Spool(self.spool_path)
        pending = sp.rows() if sp else 0
        return {"db": redact(self.db), "run_id": None, "decisions": self.decisions_seen, "written": None,
                "spooled": pending, "pending": pending, "spool": str(sp.path) if sp else None, "failures": 1,
                "last_error": f"the records process ended with code {self.exitcode} before it finished",
                "writer_cpu_s": None}
