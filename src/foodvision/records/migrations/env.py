"""Alembic environment: run the revisions on the connection handed over by
:func:`foodvision.records.database.upgrade` (``config.attributes["connection"]``)."""

from alembic import context


def _run() -> None:
    connection = context.config.attributes.get("connection")
    if connection is None:
        raise RuntimeError("run the migrations through foodvision.records.database.upgrade(), "
                           "which hands Alembic an open connection")
    context.configure(connection=connection, target_metadata=None, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


_run()
