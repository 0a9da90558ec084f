"""Alembic migrations of the results database (``script_location`` = this folder).

Revisions: ``0001`` creates schema v1, ``0002`` upgrades v1 to v2.  They are run by
:func:`foodvision.records.database.upgrade` (and ``foodvision records migrate``), never
by hand-edited SQL.
"""
