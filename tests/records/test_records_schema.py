"""Schema versions and migrations: v1 databases holding rows upgrade to v2 with nothing lost."""

import pytest
import sqlalchemy as sa

from foodvision.records.database import check_current, create_engine, normalize_url, schema_revision, upgrade
from foodvision.records.schema import SCHEMA_REVISIONS, SCHEMA_VERSION, decisions, runs

V1_RUN = {"run_id": "00000000-0000-0000-0000-000000000001", "line": "walnut", "line_id": "W1", "lot_id": "LOT-A",
          "product_code": "HALVES", "started_ms": 1_700_000_000_000, "ended_ms": 1_700_000_060_000,
          "software_version": "0.0.9", "calibration_sha256": None, "model_sha256": "ab" * 32,
          "audit_head": "cd" * 32, "audit_log": "/x/audit.jsonl", "output_dir": "/x", "config": {"seed": 1},
          "summary": {"fragments": 3}}
V1_ROWS = [
    {"item_id": 0, "reason": "shell", "decision": "reject"},
    {"item_id": 1, "reason": "meat", "decision": "accept"},
    {"item_id": 2, "reason": "dark: 40 px at the edge", "decision": "reject"},
    {"item_id": 3, "reason": "late (meat)", "decision": "accept"},
    {"item_id": 4, "reason": "3 detection(s); incomplete: bad line(s) in the product", "decision": "reject"},
]


def _v1_database(url):
    eng = create_engine(url)
    assert upgrade(eng, SCHEMA_REVISIONS[1]) == "0001"
    v1_runs = sa.table("runs", *(sa.column(k) for k in V1_RUN))
    cols = ("run_id", "item_id", "encoder_tick", "t_ms", "decision", "reason", "score", "detections", "crop")
    v1_dec = sa.table("decisions", *(sa.column(c) for c in cols))
    with eng.begin() as conn:
        conn.execute(sa.insert(v1_runs).values({**V1_RUN, "config": '{"seed": 1}', "summary": '{"fragments": 3}'}))
        conn.execute(sa.insert(v1_dec), [{"run_id": V1_RUN["run_id"], "encoder_tick": 100 * r["item_id"],
                                          "t_ms": V1_RUN["started_ms"] + r["item_id"], "score": 0.5,
                                          "detections": "{}", "crop": None, **r} for r in V1_ROWS])
    return eng


def test_a_v1_database_with_rows_migrates_to_v2(db_url):
    eng = _v1_database(db_url)
    try:
        cols = {c["name"] for c in sa.inspect(eng).get_columns("decisions")}
        assert "reason_key" not in cols and "latency_ms" not in cols
        with pytest.raises(ValueError, match="records migrate"):
            check_current(eng)
        assert upgrade(eng) == SCHEMA_REVISIONS[SCHEMA_VERSION] == "0002"
        check_current(eng)
        insp = sa.inspect(eng)
        assert {"reason_key", "latency_ms"} <= {c["name"] for c in insp.get_columns("decisions")}
        assert "records_spooled" in {c["name"] for c in insp.get_columns("runs")}
        assert "ix_decisions_t_ms" in {i["name"] for i in insp.get_indexes("decisions")}
        assert "ix_runs_lot_id" in {i["name"] for i in insp.get_indexes("runs")}
        with eng.connect() as conn:
            got = conn.execute(sa.select(decisions).order_by(decisions.c.item_id)).mappings().all()
            run = conn.execute(sa.select(runs)).mappings().one()
        assert [r["item_id"] for r in got] == [r["item_id"] for r in V1_ROWS]
        assert [r["reason"] for r in got] == [r["reason"] for r in V1_ROWS]
        assert [r["reason_key"] for r in got] == ["shell", "meat", "dark", "late", "detections"]
        assert all(r["latency_ms"] is None for r in got)
        assert run["lot_id"] == "LOT-A" and run["records_spooled"] is None and run["summary"] == {"fragments": 3}
        assert upgrade(eng) == "0002"       # again: a no-op
        with eng.connect() as conn:
            assert conn.execute(sa.select(sa.func.count()).select_from(decisions)).scalar() == len(V1_ROWS)
    finally:
        eng.dispose()


def test_an_empty_database_gets_the_whole_history(db_url):
    eng = create_engine(db_url)
    try:
        assert schema_revision(eng) is None
        assert upgrade(eng) == "0002"
        check_current(eng)
        assert schema_revision(eng) == "0002"
    finally:
        eng.dispose()


def test_urls_are_normalised_and_bad_ones_named(tmp_path):
    assert normalize_url(tmp_path / "r.sqlite") == f"sqlite:///{tmp_path / 'r.sqlite'}"
    assert normalize_url("postgresql://u@h:5/db") == "postgresql+psycopg://u@h:5/db"
    with pytest.raises(ValueError, match="postgresql://"):
        normalize_url("mysql://u@h/db")
    with pytest.raises(ValueError, match="db must be"):
        normalize_url("  ")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        create_engine(tmp_path / "missing" / "r.sqlite")
