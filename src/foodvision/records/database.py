"""Open the results database and bring its schema to the current version.

``--db`` takes either a SQLAlchemy URL or a plain path:

* ``results.sqlite`` (any path without ``://``): an embedded SQLite file (WAL journal, so
  that ``records query`` can read while a line writes);
* ``postgresql://user@host:port/dbname`` (or ``postgresql+psycopg://``): a PostgreSQL server
  through psycopg 3; ``?host=/path/to/socket/dir`` selects a unix socket.

Connections carry timeouts (connect, statement, lock wait) so that a down or slow database
turns into an error after a bounded time, which the background writer answers by spooling.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from foodvision.records._deps import require_alembic, require_sqlalchemy

__all__ = ["normalize_url", "create_engine", "upgrade", "schema_revision", "redact"]

#: seconds: connecting, one statement, waiting for a lock
DEFAULT_TIMEOUT_S = 5.0


def normalize_url(db: str | os.PathLike) -> str:
    """The SQLAlchemy URL of ``db`` (a path -> ``sqlite:///abs/path``; ``postgresql://`` -> psycopg 3).

    Parameters
    ----------
    db : str or path-like
        A file path, ``sqlite:///...``, ``postgresql://...`` or ``postgresql+psycopg://...``.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        An empty value, or a URL of a database other than SQLite or PostgreSQL.
    """
    s = str(db).strip()
    if not s:
        raise ValueError("db must be a file path (e.g. results.sqlite) or a postgresql:// URL, got an empty string")
    if "://" not in s:
        return "sqlite:///" + str(Path(s).expanduser().resolve())
    scheme = s.split("://", 1)[0].lower()
    if scheme in ("postgresql", "postgres"):
        return "postgresql+psycopg://" + s.split("://", 1)[1]
    if scheme in ("postgresql+psycopg", "sqlite", "sqlite+pysqlite"):
        return s
    raise ValueError(f"db: expected a SQLite path or a postgresql:// URL, got {scheme}:// "
                     "(the results database supports SQLite and PostgreSQL through psycopg 3)")


def redact(db: str | os.PathLike) -> str:
    """``db`` with any password replaced by ``***`` (for summaries and logs)."""
    require_sqlalchemy()
    from sqlalchemy.engine import make_url

    url = make_url(normalize_url(db))
    return url.render_as_string(hide_password=True)


def create_engine(db: str | os.PathLike, *, timeout_s: float = DEFAULT_TIMEOUT_S) -> Any:
    """A SQLAlchemy engine for ``db`` with bounded timeouts.

    Parameters
    ----------
    db : str or path-like
        See :func:`normalize_url`.  A SQLite file's folder must exist.
    timeout_s : float
        Connect timeout, statement timeout (PostgreSQL) and lock wait (both), s.

    Returns
    -------
    sqlalchemy.engine.Engine
    """
    sa = require_sqlalchemy()
    if not float(timeout_s) > 0:
        raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
    url = normalize_url(db)
    if url.startswith("sqlite"):
        path = url.split(":///", 1)[1] if ":///" in url else ""
        if path and path != ":memory:" and not Path(path).parent.exists():
            raise FileNotFoundError(f"db: folder '{Path(path).parent}' for the SQLite file does not exist: "
                                    "create it first")
        eng = sa.create_engine(url, connect_args={"timeout": float(timeout_s)})

        @sa.event.listens_for(eng, "connect")
        def _pragmas(dbapi_conn, _rec):  # noqa: ANN001
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute(f"PRAGMA busy_timeout={int(timeout_s * 1000)}")
            cur.close()

        return eng
    ms = int(timeout_s * 1000)
    return sa.create_engine(url, pool_pre_ping=True, pool_size=2, max_overflow=0,
                            connect_args={"connect_timeout": max(1, int(round(timeout_s))),
                                          "options": f"-c statement_timeout={ms} -c lock_timeout={ms}"})


def _alembic_config(connection: Any) -> Any:
    require_alembic()
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).with_name("migrations")))
    cfg.attributes["connection"] = connection
    return cfg


def upgrade(engine: Any, revision: str = "head") -> str | None:
    """Migrate the database of ``engine`` to ``revision`` (default: the newest); return the revision reached.

    An empty database gets the whole history (v1, then v2); a v1 database keeps its rows
    and gains the v2 columns.  Running it again is a no-op.

    Parameters
    ----------
    engine : sqlalchemy.engine.Engine
    revision : str
        Alembic revision (``"0001"`` = schema v1, ``"0002"`` = v2, ``"head"``).
    """
    require_alembic()
    from alembic import command

    with engine.begin() as conn:
        command.upgrade(_alembic_config(conn), revision)
    return schema_revision(engine)


def schema_revision(engine: Any) -> str | None:
    """The Alembic revision of the database (None: not a results database yet)."""
    require_alembic()
    from alembic.runtime.migration import MigrationContext

    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def check_current(engine: Any) -> None:
    """Raise ValueError unless the database is at the schema this code writes."""
    from foodvision.records.schema import SCHEMA_REVISIONS, SCHEMA_VERSION

    rev = schema_revision(engine)
    want = SCHEMA_REVISIONS[SCHEMA_VERSION]
    if rev != want:
        raise ValueError(f"db: schema revision {rev!r}, expected {want!r} (v{SCHEMA_VERSION}): run "
                         "`foodvision records migrate --db URL` to upgrade it")
