"""The command line: runs with --db, audit verify --db, records query / report / migrate / sync."""

import json

import pytest
from click.testing import CliRunner
from procs import children
from threadpoolctl import threadpool_limits

from foodvision.cli import main


def _run(args, code=0):
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code == code, (r.output, r.exception)
    return r


@pytest.fixture(scope="module")
def sorted_lot(model_path, tmp_path_factory):
    """One `walnut sort --db` run into SQLite."""
    d = tmp_path_factory.mktemp("sortcli")
    db = d / "results.sqlite"
    r = _run(["walnut", "sort", "--simulate", "--seconds", 0.5, "--model", model_path, "--out", d / "o",
              "--db", db, "--lot", "LOT-1", "--line-id", "W1", "--product-code", "HALVES", "--json"])
    summary = json.loads(r.output.strip().splitlines()[-1])
    assert not children(), "the records process ended and was reaped"
    return db, summary, d


def test_walnut_sort_with_db_records_every_decision(sorted_lot):
    db, s, _ = sorted_lot
    rec = s["records"]
    assert rec["written"] == rec["decisions"] == s["fragments"] and rec["spooled"] == 0 and rec["pending"] == 0
    assert rec["db"].startswith("sqlite:///")
    r = _run(["audit", "verify", s["audit_log"], "--db", db, "--json"])
    out = json.loads(r.output)
    assert out["ok"] and out["records"]["ok"] and out["records"]["log_decisions"] == s["fragments"]
    r = _run(["audit", "verify", s["audit_log"], "--db", db])
    assert "database OK" in r.output


def test_records_query_counts_by_decision_reason_hour_lot_and_line(sorted_lot):
    db, s, _ = sorted_lot
    q = json.loads(_run(["records", "query", "--db", db, "--json"]).output)
    assert q["decisions"] == s["fragments"] and q["runs"] == 1
    assert sum(q["by_decision"].values()) == s["fragments"]
    assert q["by_decision"].get("reject", 0) == s["rejected"]
    assert sum(r["n"] for r in q["by_reason"]) == s["fragments"]
    rej = {r["reason"]: r["n"] for r in q["by_reason"] if r["decision"] == "reject"}
    assert rej == s["reject_reasons"]
    assert sum(h["decisions"] for h in q["per_hour"]) == s["fragments"]
    assert q["per_lot"] == [{"lot": "LOT-1", "runs": 1, "decisions": s["fragments"], "rejected": s["rejected"],
                             "reject_rate": s["rejected"] / s["fragments"]}]
    assert q["per_line"][0]["line"] == "walnut" and q["per_line"][0]["line_id"] == "W1"
    assert json.loads(_run(["records", "query", "--db", db, "--lot", "OTHER", "--json"]).output)["decisions"] == 0
    later = json.loads(_run(["records", "query", "--db", db, "--from", "2999-01-01T00:00", "--json"]).output)
    assert later["decisions"] == 0 and later["filters"]["from"].startswith("2999-01-01T00:00:00")
    assert "per hour" in _run(["records", "query", "--db", db]).output
    r = _run(["records", "query", "--db", db, "--from", "yesterday"], code=2)
    assert "ISO 8601" in r.output


def test_records_report_writes_the_lot_page(sorted_lot):
    db, s, d = sorted_lot
    out = d / "report"
    _run(["records", "report", "--db", db, "--lot", "LOT-1", "--out", out])
    page = (out / "index.html").read_text()
    for f in ("reject_rate.png", "reasons.png", "latency.png"):
        assert (out / f).stat().st_size > 0 and f in page
    assert "LOT-1" in page and s["model_sha256"][:12] in page
    r = _run(["records", "report", "--db", db, "--lot", "LOT-1", "--out", out], code=2)
    assert "--force" in r.output
    r = _run(["records", "report", "--db", db, "--lot", "NOPE", "--out", d / "r2"], code=2)
    assert "LOT-1" in r.output


def test_rig_inspect_with_db_and_a_report_with_reject_images(recording, tmp_path):
    db = tmp_path / "results.sqlite"
    with threadpool_limits(1):
        r = _run(["rig", "inspect", recording, "--rig", recording / "truth.json", "--out", tmp_path / "o",
                  "--no-report", "--db", db, "--lot", "LOT-P", "--line-id", "P1", "--json"])
    s = json.loads(r.output.strip().splitlines()[-1])
    assert s["records"]["written"] == s["products"] and s["rejected"] >= 1
    out = json.loads(_run(["audit", "verify", tmp_path / "o" / "audit.jsonl", "--db", db, "--json"]).output)
    assert out["records"]["ok"] and out["records"]["log_decisions"] == s["rejected"]
    _run(["records", "report", "--db", db, "--lot", "LOT-P", "--out", tmp_path / "rep"])
    imgs = list((tmp_path / "rep").glob("worst_*.png"))
    assert len(imgs) == min(s["rejected"], 8)
    assert "No decision latency" in (tmp_path / "rep" / "index.html").read_text()


def test_options_without_db_and_a_bad_db_are_usage_errors(tmp_path, model_path):
    r = _run(["walnut", "sort", "--simulate", "--seconds", 0.1, "--model", model_path, "--out", tmp_path / "o",
              "--lot", "L"], code=2)
    assert "without --db" in r.output
    r = _run(["walnut", "sort", "--simulate", "--seconds", 0.1, "--model", model_path, "--out", tmp_path / "o",
              "--db", "mysql://x@y/z"], code=2)
    assert "postgresql://" in r.output
    r = _run(["records", "query", "--db", tmp_path / "empty.sqlite"], code=2)
    assert "records migrate" in r.output


def test_records_migrate_and_sync(tmp_path):
    from foodvision.records.spool import Spool

    db = tmp_path / "r.sqlite"
    assert "none -> 0001" in _run(["records", "migrate", "--db", db, "--to", "0001"]).output
    assert "0001 -> 0002" in _run(["records", "migrate", "--db", db]).output
    sp = Spool(tmp_path / "records-spool.jsonl")
    run = {"run_id": "r1", "line": "walnut", "started_ms": 1, "software_version": "t"}
    sp.append([{"op": "run_start", "rows": [run]},
               {"op": "decisions", "rows": [{"run_id": "r1", "item_id": i, "encoder_tick": i, "t_ms": 1,
                                             "decision": "accept", "reason": "meat", "reason_key": "meat"}
                                            for i in range(7)]}])
    r = _run(["records", "sync", sp.path, "--db", db])
    assert "7 decision rows" in r.output and not sp.path.exists()
    q = json.loads(_run(["records", "query", "--db", db, "--json"]).output)
    assert q["decisions"] == 7


def test_records_is_a_command_group_of_foodvision():
    r = _run(["--help"])
    assert "records" in r.output
    r = _run(["records", "--help"])
    for c in ("query", "report", "migrate", "sync"):
        assert c in r.output
