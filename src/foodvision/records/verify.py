"""Check that the results database holds exactly the decisions of an audit log.

The run is found by the log's chain head (stored as ``runs.audit_head`` at the end of the
run; when several runs share a head, e.g. poultry runs without a single reject, the one whose
``audit_log`` is this file).  Then, key by key (walnut: ``fragment_id``; poultry: the product
index), the log's decision records and the database rows must match in decision, reason,
score and encoder tick (and crop, for the poultry line):

* walnut: every ``"type": "decision"`` record of the log is one row, and the run has no
  other rows;
* poultry: the log records the rejects only (``"event": "reject"``): the run's rows with
  ``decision = 'reject'`` are exactly those; its accepts are counted apart.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foodvision.io.audit import verify_audit_log

__all__ = ["RecordsVerification", "verify_records", "log_decisions"]


def _score(s: Any) -> float | None:
    return None if s is None else round(float(s), 6)


def log_decisions(path: str | os.PathLike) -> tuple[str | None, dict[int, dict[str, Any]]]:
    """The line (``"walnut"``, ``"poultry"`` or None if the log says nothing) and the decisions of an audit
    log, keyed by item id, with the fields compared with the database."""
    line, out = None, {}
    with open(path, encoding="utf-8") as fh:
        for text in fh:
            r = json.loads(text)
            if r.get("type") == "run_start":
                line = "walnut"
            if r.get("type") == "decision":
                line = "walnut"
                out[int(r["fragment_id"])] = {"decision": r["decision"], "reason": r["reason"],
                                              "score": _score(r.get("score")), "encoder_tick": int(r["tick"])}
            elif r.get("event") == "reject":
                line = "poultry"
                dets = r.get("detections") or []
                out[int(r["product"])] = {"decision": "reject", "reason": "; ".join(r.get("reasons") or []),
                                          "score": _score(max(d["score"] for d in dets)) if dets else None,
                                          "encoder_tick": int(r["tick"][0]),
                                          "crop": f"crops/{r['crop']}" if r.get("crop") else None}
    return line, out


@dataclass
class RecordsVerification:
    """Result of :func:`verify_records`."""

    ok: bool
    run_id: str | None
    log_decisions: int
    db_decisions: int
    missing: list[int] = field(default_factory=list)
    extra: list[int] = field(default_factory=list)
    mismatched: list[dict[str, Any]] = field(default_factory=list)
    db_accepts_not_logged: int = 0
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "run_id": self.run_id, "log_decisions": self.log_decisions,
                "db_decisions": self.db_decisions, "missing": self.missing[:50], "extra": self.extra[:50],
                "n_missing": len(self.missing), "n_extra": len(self.extra), "n_mismatched": len(self.mismatched),
                "mismatched": self.mismatched[:20], "db_accepts_not_logged": self.db_accepts_not_logged,
                "reason": self.reason}

    def message(self) -> str:
        """One line for the terminal."""
        if self.ok:
            extra = (f" (and {self.db_accepts_not_logged} accepts the log does not record)"
                     if self.db_accepts_not_logged else "")
            return f"database OK: run {self.run_id} holds exactly the log's {self.log_decisions} decisions{extra}"
        return (f"database MISMATCH: {self.reason} (log {self.log_decisions}, database {self.db_decisions}; "
                f"missing {len(self.missing)}, extra {len(self.extra)}, different {len(self.mismatched)})")


def verify_records(log: str | os.PathLike, db: str) -> RecordsVerification:
    """Compare the decisions of the audit log ``log`` with the run the database ``db`` holds for it.

    Parameters
    ----------
    log : path-like
        A hash-chained audit log (``walnut sort`` or ``rig inspect``).
    db : str
        Database path or URL.

    Returns
    -------
    RecordsVerification
        ``ok`` only if the chain is intact and the database rows are exactly the log's
        decisions (see the module docstring).
    """
    import sqlalchemy as sa

    from foodvision.records.database import create_engine, schema_revision
    from foodvision.records.schema import decisions, runs

    path = Path(log)
    chain = verify_audit_log(path)
    if not chain.ok:
        return RecordsVerification(False, None, chain.n_records, 0,
                                   reason=f"audit log broken at line {chain.first_bad_line}: {chain.reason}")
    line, logged = log_decisions(path)
    engine = create_engine(db)
    try:
        if schema_revision(engine) is None:
            return RecordsVerification(False, None, len(logged), 0, reason="the database holds no results schema")
        with engine.connect() as conn:
            cands = conn.execute(sa.select(runs.c.run_id, runs.c.audit_log, runs.c.line)
                                 .where(runs.c.audit_head.in_({chain.head, chain.data_head}))).all()
            if len(cands) > 1:
                same = [c for c in cands if c.audit_log and Path(c.audit_log).resolve() == path.resolve()]
                cands = same if len(same) == 1 else cands
            if not cands:
                return RecordsVerification(False, None, len(logged), 0,
                                           reason=f"no run with audit head {chain.head[:16]}... in the database "
                                                  "(was the run's end still in a spool? see `foodvision records sync`)")
            if len(cands) > 1:
                return RecordsVerification(False, None, len(logged), 0,
                                           reason=f"{len(cands)} runs share audit head {chain.head[:16]}... "
                                                  "and none is recorded with this log's path")
            run = cands[0]
            rows = conn.execute(sa.select(decisions.c.item_id, decisions.c.decision, decisions.c.reason,
                                          decisions.c.score, decisions.c.encoder_tick, decisions.c.crop)
                                .where(decisions.c.run_id == run.run_id)).all()
    finally:
        engine.dispose()
    line = line or run.line
    have = {int(r.item_id): r for r in rows}
    accepts = 0
    if line == "poultry":
        accepts = sum(r.decision != "reject" for r in rows)
        have = {k: r for k, r in have.items() if r.decision == "reject"}
    missing = sorted(set(logged) - set(have))
    extra = sorted(set(have) - set(logged))
    mism = []
    for k in sorted(set(logged) & set(have)):
        r, want = have[k], logged[k]
        got = {"decision": r.decision, "reason": r.reason, "score": _score(r.score),
               "encoder_tick": int(r.encoder_tick)}
        if "crop" in want:
            got["crop"] = r.crop
        diff = {f: {"log": want[f], "db": got[f]} for f in want if want[f] != got[f]}
        if diff:
            mism.append({"item_id": k, **diff})
    ok = not (missing or extra or mism)
    why = "" if ok else ("the database misses decisions of the log" if missing else
                         "the database holds decisions the log does not" if extra else
                         "decisions differ between the log and the database")
    return RecordsVerification(ok, run.run_id, len(logged), len(have), missing, extra, mism, accepts, why)
