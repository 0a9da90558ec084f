"""A line observer that records a run and its decisions in the results database."""

from __future__ import annotations

import atexit
import time
import uuid
from pathlib import Path
from typing import Any

from foodvision.io.observers import LineObserver
from foodvision.records._rows import clean, decision_row
from foodvision.records.writer import RecordsWriter

__all__ = ["RecordsObserver"]


def _now_ms() -> int:
    return int(time.time() * 1000)


class RecordsObserver(LineObserver):
    """Write a run (metadata and one row per decision) to a results database, in the background.

    Pass it to :func:`foodvision.sorter.simulate.simulate_sort` or
    :func:`foodvision.xray.run.inspect_recording` (``observers=[obs]``), then call
    :meth:`close` after the run: it returns the counts for the run summary.  Every event
    only queues work for the :class:`~foodvision.records.writer.RecordsWriter` thread.

    Parameters
    ----------
    db : str
        Database path or URL (``results.sqlite``, ``postgresql://...``).
    spool_path : path-like
        Local spool for records the database cannot take yet (e.g. ``RUN/records-spool.jsonl``).
    line_id, lot_id, product_code : str, optional
        Which line, which lot, which product (operator-set).
    calibration_sha256, model_sha256 : str, optional
        Hashes of the calibration (rig file) and the model in use; default: the ones the
        run reports in its ``run_start`` metadata.
    audit : foodvision.io.audit.AuditLog, optional
        The run's audit log: its head at the end of the run is stored with the run (else the
        summary's ``audit.head``), the link used by ``foodvision audit verify LOG --db``.
    audit_log, output_dir : path-like, optional
        Paths stored with the run (crops are relative to ``output_dir``).
    **writer_kwargs
        Passed to :class:`~foodvision.records.writer.RecordsWriter` (batching, timeouts).
    """

    def __init__(self, db: str, spool_path: str | Path, *, line_id: str | None = None, lot_id: str | None = None,
                 product_code: str | None = None, calibration_sha256: str | None = None,
                 model_sha256: str | None = None, audit: Any = None, audit_log: str | Path | None = None,
                 output_dir: str | Path | None = None, **writer_kwargs: Any) -> None:
        for name, v in (("line_id", line_id), ("lot_id", lot_id), ("product_code", product_code)):
            if v is not None and not (isinstance(v, str) and 0 < len(v) <= 64):
                raise ValueError(f"{name} must be a non-empty string of at most 64 characters, got {v!r}")
        self.writer = RecordsWriter(db, spool_path, **writer_kwargs)
        self.line_id, self.lot_id, self.product_code = line_id, lot_id, product_code
        self.calibration_sha256, self.model_sha256 = calibration_sha256, model_sha256
        self.audit = audit
        self.audit_log = str(audit_log) if audit_log is not None else None
        self.output_dir = str(Path(output_dir).resolve()) if output_dir is not None else None
        self.run_id: str | None = None
        self.decisions_seen = 0
        # connect and check the schema now, before the line starts (bounded by the writer's timeouts)
        self.writer.start()
        self.writer.wait_ready(self.writer.timeout_s * 3)
        atexit.register(self.writer.close)    # a run that dies still writes or spools what it queued

    def run_start(self, meta: dict[str, Any]) -> None:
        from foodvision import __version__

        self.run_id = str(meta.get("run_id") or uuid.uuid4())
        self.writer.submit("run_start", {
            "run_id": self.run_id, "line": str(meta.get("line", "unknown")), "line_id": self.line_id,
            "lot_id": self.lot_id, "product_code": self.product_code, "started_ms": _now_ms(),
            "software_version": __version__,
            "calibration_sha256": self.calibration_sha256 or meta.get("rig_sha256"),
            "model_sha256": self.model_sha256 or meta.get("model_sha256"),
            "audit_log": self.audit_log, "output_dir": self.output_dir, "config": clean(meta)})

    def decisions(self, records) -> None:
        self.decisions_seen += len(records)
        self.writer.submit("decisions", list(records), decision_row, _now_ms())

    def run_end(self, summary: dict[str, Any], audit_head: str | None = None) -> None:
        """Record the end of the run; ``audit_head``: the audit log's head (default: :attr:`audit`'s, else the
        summary's ``audit.head``)."""
        head = audit_head or getattr(self.audit, "head", None) or (summary.get("audit") or {}).get("head")
        self.writer.submit("run_end", {"run_id": self.run_id, "ended_ms": _now_ms(), "audit_head": head,
                                       "summary": clean(summary)})

    def close(self) -> dict[str, Any]:
        """Finish writing (bounded wait) and return ``run_id``, ``decisions``, ``written``, ``spooled``,
        ``pending`` (still in the spool), ``spool``, ``failures``, ``last_error``."""
        from foodvision.records.database import redact

        st = self.writer.close()
        atexit.unregister(self.writer.close)
        return {"db": redact(self.writer.url), "run_id": self.run_id, "decisions": self.decisions_seen, **st}
