"""Schema v2: reason keys, decision latency, the spool count of a run, indexes for lot and time queries.

Revision ID: 0002
Revises: 0001

Adds ``decisions.reason_key`` (filled for the rows already there), ``decisions.latency_ms``
(null for v1 rows: v1 did not record it), ``runs.records_spooled`` (null for v1 runs) and
the indexes ``ix_runs_lot_id``, ``ix_runs_audit_head``, ``ix_decisions_t_ms``.
"""

import re

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

_N_DETECTIONS = re.compile(r"^\d+ detection\(s\)$")


def _reason_key(reason):
    # frozen copy of foodvision.records._reasons.reason_key as of schema v2: a migration must
    # give the same result whatever later code does
    if not reason:
        return "clean"
    key = str(reason).split("; ")[0].split(":")[0].split(" (")[0].strip()
    if _N_DETECTIONS.match(key):
        return "detections"
    return key[:64] or "clean"


def upgrade() -> None:
    with op.batch_alter_table("decisions") as b:
        b.add_column(sa.Column("reason_key", sa.String(64)))
        b.add_column(sa.Column("latency_ms", sa.Float))
        b.create_index("ix_decisions_t_ms", ["t_ms"])
    with op.batch_alter_table("runs") as b:
        b.add_column(sa.Column("records_spooled", sa.Integer))
        b.create_index("ix_runs_lot_id", ["lot_id"])
        b.create_index("ix_runs_audit_head", ["audit_head"])
    conn = op.get_bind()
    dec = sa.table("decisions", sa.column("reason"), sa.column("reason_key"))
    reasons = [r[0] for r in conn.execute(sa.select(dec.c.reason).distinct())]
    for reason in reasons:            # one UPDATE per distinct reason, not per row
        conn.execute(sa.update(dec).where(dec.c.reason == reason).values(reason_key=_reason_key(reason)))


def downgrade() -> None:
    with op.batch_alter_table("runs") as b:
        b.drop_index("ix_runs_audit_head")
        b.drop_index("ix_runs_lot_id")
        b.drop_column("records_spooled")
    with op.batch_alter_table("decisions") as b:
        b.drop_index("ix_decisions_t_ms")
        b.drop_column("latency_ms")
        b.drop_column("reason_key")
