"""Whole runs into a real database: the rows equal the audit log, also across a database outage."""

import json

import sqlalchemy as sa
from threadpoolctl import threadpool_limits

from foodvision.io.audit import AuditLog, verify_audit_log
from foodvision.io.observers import LineObserver
from foodvision.records.database import create_engine
from foodvision.records.observer import RecordsObserver
from foodvision.records.schema import decisions, runs
from foodvision.records.verify import log_decisions, verify_records


def _db_rows(url, run_id):
    eng = create_engine(url)
    try:
        with eng.connect() as conn:
            rows = conn.execute(sa.select(decisions).where(decisions.c.run_id == run_id)
                                .order_by(decisions.c.item_id)).mappings().all()
            run = conn.execute(sa.select(runs).where(runs.c.run_id == run_id)).mappings().one()
    finally:
        eng.dispose()
    return rows, run


def _assert_rows_equal_log(rows, log_path, line):
    kind, logged = log_decisions(log_path)
    assert kind == line
    got = {r["item_id"]: r for r in rows if line == "walnut" or r["decision"] == "reject"}
    assert sorted(got) == sorted(logged) and logged
    for k, want in logged.items():
        r = got[k]
        assert (r["decision"], r["reason"], r["encoder_tick"]) == (want["decision"], want["reason"],
                                                                    want["encoder_tick"])
        assert (None if r["score"] is None else round(r["score"], 6)) == want["score"]


def _sort(model, url, tmp_path, seconds=1.0, extra_observers=(), **kw):
    from foodvision.sorter.simulate import simulate_sort

    ap = tmp_path / "audit.jsonl"
    with AuditLog(ap, fsync=False) as audit:
        obs = RecordsObserver(url, tmp_path / "records-spool.jsonl", line_id="W1", lot_id="LOT-7",
                              product_code="HALVES", audit=audit, audit_log=ap, output_dir=tmp_path, **kw)
        summary = simulate_sort(seconds, 0, model, audit=audit, observers=[obs, *extra_observers])
    return summary, obs.close(), ap


def test_a_simulated_sort_is_recorded_exactly(model, pg_url, tmp_path):
    summary, st, ap = _sort(model, pg_url, tmp_path)
    assert st["written"] == st["decisions"] == summary["fragments"] == summary["decisions_logged"] > 0
    assert st["spooled"] == 0 and st["pending"] == 0
    rows, run = _db_rows(pg_url, st["run_id"])
    _assert_rows_equal_log(rows, ap, "walnut")
    assert len(rows) == summary["fragments"]
    assert (run["line"], run["line_id"], run["lot_id"], run["product_code"]) == ("walnut", "W1", "LOT-7", "HALVES")
    assert run["model_sha256"] == summary["model_sha256"]
    assert run["audit_head"] == verify_audit_log(ap).data_head   # the head before the run end
    assert run["ended_ms"] >= run["started_ms"] and run["records_spooled"] == 0
    assert run["summary"]["fragments"] == summary["fragments"]
    assert all(r["latency_ms"] is not None for r in rows)
    res = verify_records(ap, pg_url)
    assert res.ok, res.to_dict()


class _Outage(LineObserver):
    """Stops the database server after a few blocks and starts it again a few blocks later (on the line thread:
    it only simulates the outside world), waiting until the writer has noticed the outage."""

    def __init__(self, server, records, stop_at=4, start_at=9):
        self.server, self.records = server, records
        self.stop_at, self.start_at = stop_at, start_at
        self.blocks = 0
        self.stopped = self.restarted = False

    def status(self, state):
        import time

        self.blocks += 1
        if self.blocks == self.stop_at:
            self.server.stop()
            self.stopped = True
            t_end = time.monotonic() + 30
            while self.records.writer.failures == 0 and time.monotonic() < t_end:
                time.sleep(0.05)
        elif self.blocks == self.start_at:
            self.server.start()
            self.restarted = True


def test_the_database_stopped_mid_run_loses_and_duplicates_nothing(model, pg_server, pg_url, tmp_path):
    from foodvision.sorter.simulate import simulate_sort

    ap = tmp_path / "audit.jsonl"
    try:
        with AuditLog(ap, fsync=False) as audit:
            obs = RecordsObserver(pg_url, tmp_path / "records-spool.jsonl", lot_id="LOT-8", audit=audit,
                                  audit_log=ap, flush_interval_s=0.05, timeout_s=2.0, retry_s=0.1, retry_max_s=0.5,
                                  close_timeout_s=30.0)
            outage = _Outage(pg_server, obs)
            summary = simulate_sort(1.0, 1, model, audit=audit, observers=[obs, outage])
    finally:
        if outage.stopped and not outage.restarted:
            pg_server.start()
    assert outage.stopped and outage.restarted
    st = obs.close()
    assert st["spooled"] > 0 and st["pending"] == 0 and st["failures"] >= 1
    assert st["written"] == st["decisions"] == summary["fragments"]
    rows, run = _db_rows(pg_url, st["run_id"])
    assert len(rows) == len({r["item_id"] for r in rows}) == summary["decisions_logged"]
    _assert_rows_equal_log(rows, ap, "walnut")
    assert run["records_spooled"] == st["spooled"]
    assert verify_records(ap, pg_url).ok
    assert not (tmp_path / "records-spool.jsonl").exists()


def test_a_simulated_inspection_is_recorded_exactly(recording, pg_url, tmp_path):
    from foodvision.xray.run import inspect_recording

    out = tmp_path / "o"
    obs = RecordsObserver(pg_url, out / "records-spool.jsonl", line_id="P1", lot_id="LOT-9", output_dir=out,
                          calibration_sha256="ee" * 32)
    with threadpool_limits(1):
        s = inspect_recording(recording, recording / "truth.json", out, report=False, observers=[obs])
    st = obs.close()
    assert st["written"] == st["decisions"] == s["products"] and s["rejected"] >= 1
    rows, run = _db_rows(pg_url, st["run_id"])
    assert len(rows) == s["products"]
    _assert_rows_equal_log(rows, out / "audit.jsonl", "poultry")
    products = json.loads((out / "products.json").read_text())
    assert [r["decision"] for r in rows] == [p["decision"] for p in products]
    for r in rows:
        assert r["crop"] and (out / r["crop"]).exists()
    assert run["line"] == "poultry" and run["audit_head"] == s["audit"]["head"]
    assert run["calibration_sha256"] == "ee" * 32
    res = verify_records(out / "audit.jsonl", pg_url)
    assert res.ok and res.db_accepts_not_logged == s["products"] - s["rejected"]


def test_verification_finds_a_missing_and_an_altered_row(model, tmp_path):
    url = str(tmp_path / "r.sqlite")
    summary, st, ap = _sort(model, url, tmp_path, seconds=0.5)
    assert verify_records(ap, url).ok
    eng = create_engine(url)
    try:
        with eng.begin() as conn:
            ids = [r[0] for r in conn.execute(sa.select(decisions.c.item_id).order_by(decisions.c.item_id))]
            conn.execute(sa.delete(decisions).where(decisions.c.item_id == ids[0]))
            conn.execute(sa.update(decisions).where(decisions.c.item_id == ids[1]).values(decision="sneaky"))
    finally:
        eng.dispose()
    res = verify_records(ap, url)
    assert not res.ok and res.missing == [ids[0]] and [m["item_id"] for m in res.mismatched] == [ids[1]]
    assert "decision" in res.mismatched[0]
    other = tmp_path / "other.sqlite"
    res = verify_records(ap, str(other))
    assert not res.ok and "no results schema" in res.reason
