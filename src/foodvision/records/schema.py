"""The results database schema (SQLAlchemy Core), version 2.

Two tables:

``runs``
    one row per run of a line: ``run_id`` (UUID, the key), ``line`` (``"walnut"`` or
    ``"poultry"``), ``line_id``, ``lot_id``, ``product_code`` (operator-set), ``started_ms`` /
    ``ended_ms`` (UTC, ms since the Unix epoch), ``software_version``, ``calibration_sha256``,
    ``model_sha256``, ``audit_head`` (the hash-chained audit log's last hash, the link
    between the log and the database), ``audit_log`` and ``output_dir`` (paths), ``config``
    and ``summary`` (JSON), ``records_spooled`` (v2: decisions that went through the
    local spool because the database was down or slow).
``decisions``
    one row per decision, keyed ``(run_id, item_id)`` (the fragment id of the walnut
    sorter, the product index of the poultry line): inserting a row twice is a no-op, so a
    batch re-sent after a failure is never duplicated.  ``encoder_tick``, ``t_ms`` (UTC ms),
    ``decision`` (``accept``, ``reject``, ``unejectable``), ``reason`` (full text),
    ``reason_key`` (v2: the reason without details, :func:`foodvision.records._reasons.reason_key`),
    ``score`` (walnut: the shell score; poultry: the strongest detection's z), ``latency_ms``
    (v2, walnut), ``detections`` (JSON summary), ``crop`` (image path relative to the run's
    ``output_dir``, or null).

The history of the schema is in :mod:`foodvision.records.migrations` (Alembic revisions
``0001`` = v1 and ``0002`` = v2); :data:`SCHEMA_VERSION` is the revision this code writes.
"""

from __future__ import annotations

from foodvision.records._deps import require_sqlalchemy

sa = require_sqlalchemy()

__all__ = ["metadata", "runs", "decisions", "SCHEMA_VERSION", "SCHEMA_REVISIONS"]

#: Alembic revision of each schema version
SCHEMA_REVISIONS = {1: "0001", 2: "0002"}
#: the schema version this code reads and writes
SCHEMA_VERSION = 2

metadata = sa.MetaData()

runs = sa.Table(
    "runs", metadata,
    sa.Column("run_id", sa.String(36), primary_key=True),
    sa.Column("line", sa.String(16), nullable=False),
    sa.Column("line_id", sa.String(64)),
    sa.Column("lot_id", sa.String(64)),
    sa.Column("product_code", sa.String(64)),
    sa.Column("started_ms", sa.BigInteger, nullable=False),
    sa.Column("ended_ms", sa.BigInteger),
    sa.Column("software_version", sa.String(32), nullable=False),
    sa.Column("calibration_sha256", sa.String(64)),
    sa.Column("model_sha256", sa.String(64)),
    sa.Column("audit_head", sa.String(64)),
    sa.Column("audit_log", sa.Text),
    sa.Column("output_dir", sa.Text),
    sa.Column("config", sa.JSON),
    sa.Column("summary", sa.JSON),
    sa.Column("records_spooled", sa.Integer),
    sa.Index("ix_runs_lot_id", "lot_id"),
    sa.Index("ix_runs_audit_head", "audit_head"),
)

decisions = sa.Table(
    "decisions", metadata,
    sa.Column("run_id", sa.String(36), sa.ForeignKey("runs.run_id"), primary_key=True),
    sa.Column("item_id", sa.BigInteger, primary_key=True, autoincrement=False),
    sa.Column("encoder_tick", sa.BigInteger, nullable=False),
    sa.Column("t_ms", sa.BigInteger, nullable=False),
    sa.Column("decision", sa.String(16), nullable=False),
    sa.Column("reason", sa.Text, nullable=False),
    sa.Column("score", sa.Float),
    sa.Column("detections", sa.JSON),
    sa.Column("crop", sa.Text),
    sa.Column("reason_key", sa.String(64)),
    sa.Column("latency_ms", sa.Float),
    sa.Index("ix_decisions_t_ms", "t_ms"),
)
