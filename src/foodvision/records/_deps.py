"""Import the database stack lazily, with an error that names the extra to install."""

from __future__ import annotations

from typing import Any


def require_sqlalchemy() -> Any:
    """Return the ``sqlalchemy`` module; raise ImportError naming the ``records`` extra if it is missing."""
    try:
        import sqlalchemy
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("the results database needs SQLAlchemy and Alembic: install them with "
                          "`pip install 'foodvision[records]'`") from exc
    return sqlalchemy


def require_alembic() -> Any:
    """Return the ``alembic`` package; raise ImportError naming the ``records`` extra if it is missing."""
    require_sqlalchemy()
    try:
        import alembic
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "schema migrations need Alembic: install it with `pip install 'foodvision[records]'`"
        ) from exc
    return alembic
