"""Production records: the results database of every run, and what a quality manager asks of it.

Every run (``walnut sort --db``, ``rig inspect --db``) writes its metadata (line, lot,
product, times, software version, calibration and model hashes, the audit log's head) and
one row per decision to a database: SQLite by default, PostgreSQL for a plant server.

Modules
-------
schema      : the tables (SQLAlchemy Core), schema version 2
migrations  : Alembic revisions 0001 (v1) and 0002 (v2)
database    : URLs, engines with timeouts, :func:`upgrade`
writer      : the background writer with its local spool (never on the line's critical path)
spool       : the spool file
observer    : :class:`RecordsObserver`, the line observer that feeds the writer
process     : :class:`RecordsProcess`, the observer and its writer in a child process (``--db``)
query       : counts by decision, reason, hour, lot and line
report      : the shift / lot report page
verify      : the database against an audit log
cli         : ``foodvision records query | report | migrate | sync``

The database stack (SQLAlchemy, Alembic, psycopg) is the ``records`` extra; it is imported
only when a database is used.
"""

__all__ = ["RecordsObserver", "RecordsProcess", "RecordsWriter", "create_engine", "upgrade", "query_records",
           "write_lot_report", "verify_records"]

_WHERE = {"RecordsObserver": "observer", "RecordsProcess": "process", "RecordsWriter": "writer",
          "create_engine": "database", "upgrade": "database", "query_records": "query", "write_lot_report": "report",
          "verify_records": "verify"}


def __getattr__(name: str):
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f"foodvision.records.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'foodvision.records' has no attribute {name!r}")
