"""Counts a quality manager asks for: by decision and reason, per hour, per lot, per line."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

__all__ = ["parse_time", "iso_ms", "query_records"]

_HOUR_MS = 3_600_000


def parse_time(text: str | None, name: str = "time") -> int | None:
    """UTC milliseconds of an ISO 8601 time (``2026-12-17T06:00``; no zone means UTC); None passes through.

    Raises
    ------
    ValueError
        Naming ``name`` and showing the expected form.
    """
    if text is None:
        return None
    try:
        t = datetime.fromisoformat(str(text).strip().replace("Z", "+00:00"))
    except ValueError:
        raise ValueError(f"{name}: expected an ISO 8601 time such as 2026-12-17T06:00 or "
                         f"2026-12-17T06:00:00+01:00 (no zone = UTC), got {text!r}") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return int(t.timestamp() * 1000)


def iso_ms(ms: int | None) -> str | None:
    """ISO 8601 UTC text of a time in ms since the epoch (seconds resolution)."""
    if ms is None:
        return None
    return datetime.fromtimestamp(ms / 1000, tz=UTC).isoformat(timespec="seconds")


def _where(lot: str | None, t_from: int | None, t_to: int | None) -> list[Any]:
    from foodvision.records.schema import decisions, runs

    conds = []
    if lot is not None:
        conds.append(runs.c.lot_id == lot)
    if t_from is not None:
        conds.append(decisions.c.t_ms >= t_from)
    if t_to is not None:
        conds.append(decisions.c.t_ms < t_to)
    return conds


def _rate(rej: int, n: int) -> float | None:
    return rej / n if n else None


def query_records(engine: Any, *, lot: str | None = None, t_from: int | None = None,
                  t_to: int | None = None) -> dict[str, Any]:
    """Aggregate the decisions of a results database.

    Parameters
    ----------
    engine : sqlalchemy.engine.Engine
        A results database (:func:`foodvision.records.database.create_engine`).
    lot : str, optional
        Only this lot.
    t_from, t_to : int, optional
        Only decisions with ``t_from <= t_ms < t_to`` (UTC ms since the epoch, see :func:`parse_time`).

    Returns
    -------
    dict
        ``filters``, ``runs``, ``decisions``, ``by_decision`` ({decision: n}), ``by_reason``
        (rows of decision, reason key, n), ``per_hour`` (UTC hour, decisions, rejected,
        reject rate), ``per_lot`` and ``per_line`` (runs, decisions, rejected, reject rate).
        Rejected counts ``decision = 'reject'``; ``unejectable`` (decided to reject after
        its last chance to fire) is counted by decision.
    """
    import sqlalchemy as sa

    from foodvision.records.schema import decisions, runs

    if t_from is not None and t_to is not None and t_to <= t_from:
        raise ValueError(f"--to must be later than --from, got from {iso_ms(t_from)} to {iso_ms(t_to)}")
    j = decisions.join(runs, decisions.c.run_id == runs.c.run_id)
    conds = _where(lot, t_from, t_to)
    rej = sa.func.sum(sa.case((decisions.c.decision == "reject", 1), else_=0))
    n = sa.func.count()

    def grouped(*cols):
        return sa.select(*cols, n, rej).select_from(j).where(*conds).group_by(*cols).order_by(*cols)

    with engine.connect() as conn:
        by_dec = conn.execute(sa.select(decisions.c.decision, n).select_from(j).where(*conds)
                              .group_by(decisions.c.decision).order_by(decisions.c.decision)).all()
        by_reason = conn.execute(sa.select(decisions.c.decision, decisions.c.reason_key, n).select_from(j).where(*conds)
                                 .group_by(decisions.c.decision, decisions.c.reason_key)
                                 .order_by(decisions.c.decision, sa.desc(n))).all()
        hour = (decisions.c.t_ms // _HOUR_MS).label("hour")
        per_hour = conn.execute(grouped(hour)).all()
        per_lot = conn.execute(sa.select(runs.c.lot_id, sa.func.count(sa.distinct(runs.c.run_id)), n, rej)
                               .select_from(j).where(*conds).group_by(runs.c.lot_id).order_by(runs.c.lot_id)).all()
        per_line = conn.execute(sa.select(runs.c.line, runs.c.line_id, sa.func.count(sa.distinct(runs.c.run_id)),
                                          n, rej)
                                .select_from(j).where(*conds).group_by(runs.c.line, runs.c.line_id)
                                .order_by(runs.c.line, runs.c.line_id)).all()
        n_runs = conn.execute(sa.select(sa.func.count(sa.distinct(runs.c.run_id)))
                              .select_from(j).where(*conds)).scalar()
    total = sum(int(r[1]) for r in by_dec)
    return {
        "filters": {"lot": lot, "from": iso_ms(t_from), "to": iso_ms(t_to)},
        "runs": int(n_runs or 0),
        "decisions": total,
        "by_decision": {r[0]: int(r[1]) for r in by_dec},
        "by_reason": [{"decision": r[0], "reason": r[1], "n": int(r[2])} for r in by_reason],
        "per_hour": [{"hour": iso_ms(int(r[0]) * _HOUR_MS), "decisions": int(r[1]), "rejected": int(r[2] or 0),
                      "reject_rate": _rate(int(r[2] or 0), int(r[1]))} for r in per_hour],
        "per_lot": [{"lot": r[0], "runs": int(r[1]), "decisions": int(r[2]), "rejected": int(r[3] or 0),
                     "reject_rate": _rate(int(r[3] or 0), int(r[2]))} for r in per_lot],
        "per_line": [{"line": r[0], "line_id": r[1], "runs": int(r[2]), "decisions": int(r[3]),
                      "rejected": int(r[4] or 0), "reject_rate": _rate(int(r[4] or 0), int(r[3]))}
                     for r in per_line],
    }
