"""The ``--db`` options of the run commands (``walnut sort``, ``rig inspect``) and their observer.

Importing this module does not import the database stack: a run without ``--db`` needs
neither SQLAlchemy nor a driver.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

__all__ = ["db_options", "check_db_options", "records_observer", "records_line"]


def db_options(f: Callable) -> Callable:
    """Add ``--db``, ``--line-id``, ``--lot`` and ``--product-code`` to a click command."""
    opts = [
        click.option("--db", "db", default=None, metavar="URL",
                     help="Also write the run and every decision to this results database: a SQLite file "
                          "(e.g. results.sqlite) or postgresql://user@host/dbname. Written in the background; "
                          "if the database is down the records spool to RUN/records-spool.jsonl and catch up."),
        click.option("--line-id", default=None, help="Line id stored with the run (with --db)."),
        click.option("--lot", "lot", default=None, help="Lot id stored with the run (with --db)."),
        click.option("--product-code", default=None, help="Operator-set product code stored with the run (with --db)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def check_db_options(db: str | None, line_id: str | None = None, lot: str | None = None,
                     product_code: str | None = None) -> None:
    """A usage error for ``--line-id``, ``--lot`` or ``--product-code`` given without ``--db``."""
    if db is None:
        given = [n for n, v in (("--line-id", line_id), ("--lot", lot), ("--product-code", product_code)) if v]
        if given:
            raise click.UsageError(f"{', '.join(given)} given without --db: they are stored with the run in the "
                                   "results database; add --db results.sqlite (or a postgresql:// URL)")


def records_observer(db: str | None, run_dir: str | Path, *, line_id: str | None = None, lot: str | None = None,
                     product_code: str | None = None, calibration_file: str | Path | None = None,
                     preload: tuple[str, ...] = (), **kw: Any) -> Any:
    """A :class:`~foodvision.records.observer.RecordsObserver` spooling to ``run_dir/records-spool.jsonl``,
    run in a child process (:class:`~foodvision.records.process.RecordsProcess`), or None without
    ``--db``; a usage error for ``--lot`` & co. without ``--db`` or a bad ``--db``.

    ``calibration_file``: its SHA-256 is stored as the run's calibration hash.  ``preload``: modules
    of the decision objects (``foodvision.sorter.decision`` for the walnut line)."""
    check_db_options(db, line_id, lot, product_code)
    if db is None:
        return None
    try:
        from foodvision.io.sidecar import SidecarError
        from foodvision.records.process import RecordsProcess

        if calibration_file is not None:
            import hashlib

            kw["calibration_sha256"] = hashlib.sha256(Path(calibration_file).read_bytes()).hexdigest()
        if "audit_log" in kw and kw["audit_log"] is not None:
            kw["audit_log"] = str(kw["audit_log"])
        return RecordsProcess(db, Path(run_dir) / "records-spool.jsonl", line_id=line_id, lot_id=lot,
                              product_code=product_code, output_dir=str(run_dir), preload=preload, **kw)
    except (ValueError, ImportError, FileNotFoundError, SidecarError) as exc:
        raise click.UsageError(f"--db: {exc}") from None


def records_line(rec: dict[str, Any]) -> str:
    """One terminal line about a run's records (from ``summary["records"]``)."""
    s = (f"records: {rec['written']} of {rec['decisions']} decisions written to {rec['db']} "
         f"(run {rec['run_id']}); {rec['spooled']} went through the spool")
    if rec.get("pending"):
        s += (f"; {rec['pending']} still in {rec['spool']}: catch up with "
              f"`foodvision records sync {rec['spool']} --db URL`")
    return s
