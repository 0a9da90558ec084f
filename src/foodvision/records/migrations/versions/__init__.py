"""Alembic revisions of the results database, one file per schema version."""
