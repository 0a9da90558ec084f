"""`rig inspect` outputs under faults: bad inputs touch nothing, a killed run's records survive the rerun,
two inspections of one folder never run at once (real processes; kill -9 by pid)."""

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from fault_harness import patched_run, wait_for
from fillet_pass import record_fillet_pass
from threadpoolctl import threadpool_limits

from foodvision.cli import main
from foodvision.io.audit import verify_audit_log


@pytest.fixture(scope="module")
def fillet_rec(tmp_path_factory):
    """Two contaminated fillets of the default rig (at least one reject) and the rig file."""
    rec = record_fillet_pass(tmp_path_factory.mktemp("poultry"), 2, contaminated_fraction=1.0)
    return rec, rec / "truth.json"


def _inspect(rec, rig, out, *extra, code=0):
    with threadpool_limits(1):
        r = CliRunner().invoke(main, ["rig", "inspect", str(rec), "--rig", str(rig), "--out", str(out),
                                      "--no-report", "--json", *map(str, extra)])
    assert r.exit_code == code, (r.output, r.exception)
    return r


def _runs(log):
    return [json.loads(ln) for ln in Path(log).read_text().splitlines() if '"_audit"' in ln]


def test_bad_rig_over_an_existing_run_touches_nothing(fillet_rec, tmp_path):
    rec, rig = fillet_rec
    out = tmp_path / "o"
    s = json.loads(_inspect(rec, rig, out).output.strip().splitlines()[-1])
    assert s["audit"]["ok"] and s["audit"]["signed"]
    assert s["audit"]["head"] == verify_audit_log(out / "audit.jsonl").head      # the summary records the head
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    bad = tmp_path / "BAD.json"
    bad.write_text(json.dumps({**json.loads(rig.read_text()), "xray": {"f": "ten"}}))
    r = _inspect(rec, bad, out, "--force", code=2)
    assert "error" in r.output
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    # a failed inspection into a new folder leaves nothing behind that blocks the rerun
    fresh = tmp_path / "fresh"
    _inspect(rec, bad, fresh, code=2)
    assert not (fresh / "audit.jsonl").exists()
    _inspect(rec, rig, fresh)


def test_killed_inspection_keeps_its_records_and_the_rerun_appends(fillet_rec, tmp_path):
    rec, rig = fillet_rec
    out = tmp_path / "o"
    log = out / "audit.jsonl"
    proc, _, _ = patched_run(["rig", "inspect", rec, "--rig", rig, "--out", out, "--no-report", "--json"], "kill",
                             tmp_path)
    proc.communicate(timeout=900)
    assert proc.returncode == -9
    killed = log.read_text()
    rejects = [ln for ln in killed.splitlines() if '"event":"reject"' in ln]
    assert rejects and not (out / "inspection.json").exists()
    assert not verify_audit_log(log).ok and verify_audit_log(log, live=True).ok      # cut, but intact so far
    # the rerun needs no --force (no results yet), keeps every record of the killed run and says it was interrupted
    s = json.loads(_inspect(rec, rig, out).output.strip().splitlines()[-1])
    text = log.read_text()
    assert text.startswith(killed)
    res = verify_audit_log(log)
    assert res.ok and res.runs == 2 and any("interrupted" in w for w in res.warnings)
    starts = [m for m in _runs(log) if m["_audit"] == "run-start"]
    assert starts[1]["previous_run"] == "interrupted" and starts[1]["stale_lock_taken_over"]["pid"] == proc.pid
    assert s["audit"]["previous_run"] == "interrupted" and s["audit"]["run_records"] == s["rejected"]
    # --force over a finished run replaces the results, never the records
    _inspect(rec, rig, out, code=2)
    _inspect(rec, rig, out, "--force")
    assert log.read_text().startswith(text) and verify_audit_log(log).runs == 3


def test_two_inspections_of_one_folder_do_not_run_at_once(fillet_rec, tmp_path):
    rec, rig = fillet_rec
    out = tmp_path / "o"
    proc, ready, go = patched_run(["rig", "inspect", rec, "--rig", rig, "--out", out, "--no-report", "--json"],
                                  "pause", tmp_path)
    try:
        wait_for(ready, proc)
        r = _inspect(rec, rig, out, code=2)
        msg = " ".join(r.output.split())
        assert f"pid {proc.pid}" in msg and "another process" in msg
        r = _inspect(rec, rig, out, "--force", code=2)         # --force does not break a live writer's lock
        assert f"pid {proc.pid}" in " ".join(r.output.split())
    finally:
        go.touch()
        stdout, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 0, stderr
    s = json.loads(stdout.strip().splitlines()[-1])
    assert s["audit"]["ok"] and verify_audit_log(out / "audit.jsonl").runs == 1


def test_inspection_whose_log_does_not_verify_exits_nonzero(fillet_rec, tmp_path, monkeypatch):
    from foodvision.io import audit
    from foodvision.xray import run

    rec, rig = fillet_rec
    real = audit.verify_audit_log

    def cut_then_verify(path, **kw):      # the log loses its tail on the disk between the run and the check
        lines = Path(path).read_text().splitlines(keepends=True)
        Path(path).write_text("".join(lines[:-1]))
        return real(path, **kw)

    monkeypatch.setattr(run, "verify_audit_log", cut_then_verify)
    r = _inspect(rec, rig, tmp_path / "o", code=1)
    assert "does not verify" in " ".join(r.output.split())
    assert json.loads((tmp_path / "o" / "inspection.json").read_text())["audit"]["ok"] is False
