"""The background writer: batches, idempotent keys, the spool when the database is down or slow."""

import threading
import time

import pytest
import sqlalchemy as sa

from foodvision.records._rows import poultry_row
from foodvision.records.database import create_engine, upgrade
from foodvision.records.schema import decisions, runs
from foodvision.records.spool import Spool
from foodvision.records.writer import RecordsWriter, sync_spool, write_ops

RUN = "11111111-2222-3333-4444-555555555555"


def _product(i):
    dec = "reject" if i % 3 == 0 else "accept"
    return {"index": i, "ticks": [10 * i, 10 * i + 8], "u_range": [0, 5], "decision": dec,
            "reasons": ["1 detection(s)"] if dec == "reject" else [],
            "detections": [{"score": 5.0 + i, "size_mm": 2.0, "contrast": 0.1, "along_mm": 1.0, "across_mm": 2.0,
                            "bbox": [10 * i, 10 * i + 2, 1, 3]}] if dec == "reject" else [],
            "bad_ticks": 0, "crop": None}


def _run_row():
    return {"run_id": RUN, "line": "poultry", "line_id": "P1", "lot_id": "L", "product_code": None,
            "started_ms": int(time.time() * 1000), "software_version": "test", "config": {}}


def _rows(url):
    eng = create_engine(url)
    try:
        with eng.connect() as conn:
            ids = [r[0] for r in conn.execute(sa.select(decisions.c.item_id).order_by(decisions.c.item_id))]
            run = conn.execute(sa.select(runs)).mappings().all()
    finally:
        eng.dispose()
    return ids, run


def _wait(cond, timeout=30.0):
    t_end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > t_end:
            raise AssertionError("condition not reached in time")
        time.sleep(0.05)


def test_writing_the_same_operations_twice_duplicates_nothing(db_url):
    eng = create_engine(db_url)
    try:
        upgrade(eng)
        ops = [{"op": "run_start", "rows": [_run_row()]},
               {"op": "decisions", "rows": [poultry_row(_product(i), RUN, 1000 + i) for i in range(50)]},
               {"op": "run_end", "rows": [{"run_id": RUN, "ended_ms": 5, "audit_head": "0" * 64}]}]
        assert write_ops(eng, ops) == 50
        assert write_ops(eng, ops) == 50          # a replay after an unknown commit outcome
    finally:
        eng.dispose()
    ids, run = _rows(db_url)
    assert ids == list(range(50))
    assert len(run) == 1 and run[0]["ended_ms"] == 5


def test_the_writer_spools_while_postgresql_is_down_and_catches_up(pg_server, pg_url, tmp_path):
    w = RecordsWriter(pg_url, tmp_path / "spool.jsonl", flush_interval_s=0.05, timeout_s=2.0, retry_s=0.1,
                      retry_max_s=0.3, close_timeout_s=30.0).start()
    w.submit("run_start", _run_row())
    w.submit("decisions", [_product(i) for i in range(0, 40)], poultry_row, 1)
    _wait(lambda: w.written == 40)
    pg_server.stop()
    try:
        w.submit("decisions", [_product(i) for i in range(40, 70)], poultry_row, 2)
        _wait(lambda: w.spooled == 30)
        assert Spool(tmp_path / "spool.jsonl").rows() == 30
        w.submit("decisions", [_product(i) for i in range(70, 100)], poultry_row, 3)
        _wait(lambda: w.spooled == 60)   # in order: once spooling, later rows follow the spool
    finally:
        pg_server.start()
    w.submit("run_end", {"run_id": RUN, "ended_ms": 9, "audit_head": "ab" * 32})
    st = w.close()
    assert st["spooled"] == 60 and st["written"] == 100 and st["pending"] == 0 and st["spool"] is None
    assert st["failures"] >= 1 and "OperationalError" in st["last_error"]
    ids, run = _rows(pg_url)
    assert ids == list(range(100))
    assert run[0]["records_spooled"] == 60 and run[0]["audit_head"] == "ab" * 32


def test_a_slow_database_counts_as_down(pg_url, tmp_path):
    """A table locked by another session: the insert waits past the timeout, the batch is spooled."""
    w = RecordsWriter(pg_url, tmp_path / "spool.jsonl", flush_interval_s=0.05, timeout_s=1.0, retry_s=0.1,
                      retry_max_s=0.2, close_timeout_s=30.0).start()
    w.submit("run_start", _run_row())
    w.submit("decisions", [_product(0)], poultry_row, 1)
    _wait(lambda: w.written == 1)
    eng = create_engine(pg_url, timeout_s=60)
    release = threading.Event()

    def hold_lock():
        with eng.begin() as conn:
            conn.execute(sa.text("LOCK TABLE decisions IN ACCESS EXCLUSIVE MODE"))
            release.wait(60)

    t = threading.Thread(target=hold_lock)
    t.start()
    try:
        time.sleep(0.3)
        w.submit("decisions", [_product(i) for i in range(1, 20)], poultry_row, 2)
        _wait(lambda: w.spooled == 19)
    finally:
        release.set()
        t.join(60)
        eng.dispose()
    st = w.close()
    assert st["written"] == 20 and st["pending"] == 0
    assert _rows(pg_url)[0] == list(range(20))


def test_records_left_in_the_spool_are_reported_and_synced_later(pg_server, pg_url, tmp_path):
    w = RecordsWriter(pg_url, tmp_path / "spool.jsonl", flush_interval_s=0.05, timeout_s=1.0, retry_s=0.1,
                      retry_max_s=0.2, close_timeout_s=0.5).start()
    pg_server.stop()
    try:
        w.submit("run_start", _run_row())
        w.submit("decisions", [_product(i) for i in range(25)], poultry_row, 1)
        w.submit("run_end", {"run_id": RUN, "ended_ms": 9, "audit_head": "ef" * 32})
        st = w.close()
        assert st["written"] == 0 and st["spooled"] == 25 and st["pending"] == 25
        assert st["spool"] == str(tmp_path / "spool.jsonl")
    finally:
        pg_server.start()
    r = sync_spool(pg_url, tmp_path / "spool.jsonl")
    assert r == {"operations": 3, "decision_rows": 25}
    assert not (tmp_path / "spool.jsonl").exists()
    ids, run = _rows(pg_url)
    assert ids == list(range(25)) and run[0]["records_spooled"] == 25


def test_a_torn_last_spool_line_is_skipped(tmp_path):
    sp = Spool(tmp_path / "s.jsonl")
    sp.append([{"op": "decisions", "rows": [{"a": 1}]}, {"op": "decisions", "rows": [{"a": 2}, {"a": 3}]}])
    with open(sp.path, "a") as fh:
        fh.write('{"op": "decisions", "rows": [{"a"')
    assert sp.rows() == 3 and len(sp.read()) == 2
    sp.clear()
    assert not sp and sp.read() == []


def test_writer_parameters_are_validated(tmp_path):
    with pytest.raises(ValueError, match="batch_rows"):
        RecordsWriter(str(tmp_path / "r.sqlite"), tmp_path / "s", batch_rows=0)
    with pytest.raises(ValueError, match="timeout_s"):
        RecordsWriter(str(tmp_path / "r.sqlite"), tmp_path / "s", timeout_s=-1)
    w = RecordsWriter(str(tmp_path / "r.sqlite"), tmp_path / "s").start()
    w.close()
    with pytest.raises(RuntimeError, match="closed"):
        w.submit("run_start", _run_row())


def test_a_database_down_when_the_run_starts_is_caught_up_later(pg_server, pg_url, tmp_path):
    from foodvision.records.observer import RecordsObserver

    pg_server.stop()
    try:
        obs = RecordsObserver(pg_url, tmp_path / "spool.jsonl", lot_id="L", timeout_s=1.0, flush_interval_s=0.05,
                              retry_s=0.1, retry_max_s=0.3, close_timeout_s=30.0)
        assert not obs.writer.wait_ready(0)          # it tried, before the line started, and failed
        obs.run_start({"line": "poultry"})
        obs.decisions([_product(i) for i in range(12)])
        _wait(lambda: obs.writer.spooled == 12)
    finally:
        pg_server.start()
    obs.run_end({"audit": {"head": "12" * 32}})
    st = obs.close()
    assert st["written"] == st["decisions"] == 12 and st["spooled"] == 12 and st["pending"] == 0
    ids, run = _rows(pg_url)
    assert ids == list(range(12)) and run[0]["audit_head"] == "12" * 32 and run[0]["lot_id"] == "L"
