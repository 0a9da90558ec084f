"""Schema v1: runs and decisions.

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "runs",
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
    )
    op.create_table(
        "decisions",
        sa.Column("run_id", sa.String(36), sa.ForeignKey("runs.run_id"), primary_key=True),
        sa.Column("item_id", sa.BigInteger, primary_key=True, autoincrement=False),
        sa.Column("encoder_tick", sa.BigInteger, nullable=False),
        sa.Column("t_ms", sa.BigInteger, nullable=False),
        sa.Column("decision", sa.String(16), nullable=False),
        sa.Column("reason", sa.Text, nullable=False),
        sa.Column("score", sa.Float),
        sa.Column("detections", sa.JSON),
        sa.Column("crop", sa.Text),
    )


def downgrade() -> None:
    op.drop_table("decisions")
    op.drop_table("runs")
