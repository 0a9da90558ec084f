"""`walnut sort` outputs under faults and forgeries: a bad input touches no log, --force never deletes
records, one writer per log (real processes, kill -9 by pid), signed models only."""

import json
import shutil
from pathlib import Path

from click.testing import CliRunner
from fault_harness import forge_model, patched_run, wait_for

from foodvision.cli import main
from foodvision.io.audit import verify_audit_log


def _sort(model_path, *extra, code=0, seconds="0.2"):
    r = CliRunner().invoke(main, ["walnut", "sort", "--simulate", "--seconds", seconds, "--model", str(model_path),
                                  "--json", *map(str, extra)])
    assert r.exit_code == code, (r.output, r.exception)
    return r


def _summary(r):
    return json.loads(r.output.strip().splitlines()[-1])


def test_bad_model_with_force_deletes_no_log_and_leaves_no_run_folder(model_path, tmp_path):
    log = tmp_path / "LOG.jsonl"
    s = _summary(_sort(model_path, "--audit", log, "--out", tmp_path / "runs"))
    assert s["audit"]["ok"] and s["audit"]["head"] == verify_audit_log(log).head
    before = log.read_bytes()
    trunc = tmp_path / "TRUNCATED.skops"
    trunc.write_bytes(Path(model_path).read_bytes()[:2000])
    r = _sort(trunc, "--audit", log, "--force", "--out", tmp_path / "runs2", code=2)
    assert "--model" in r.output
    assert log.read_bytes() == before and not list(tmp_path.glob("LOG.jsonl.old-*"))
    assert not (tmp_path / "runs2").exists() or not list((tmp_path / "runs2").iterdir())
    # an existing log is refused without --force, moved aside (kept, verifiable) with it
    r = _sort(model_path, "--audit", log, "--out", tmp_path / "runs", code=2)
    assert "--force" in r.output and log.read_bytes() == before
    _sort(model_path, "--audit", log, "--force", "--out", tmp_path / "runs")
    old = tmp_path / "LOG.jsonl.old-001"
    assert old.read_bytes() == before and verify_audit_log(old).ok and verify_audit_log(log).ok
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["run-001", "run-002"]


def test_two_sorts_on_one_log_do_not_run_at_once(model_path, tmp_path):
    log = tmp_path / "SAME.jsonl"
    proc, ready, go = patched_run(["walnut", "sort", "--simulate", "--seconds", "0.5", "--model", model_path,
                                   "--audit", log, "--out", tmp_path / "a", "--json"], "pause", tmp_path)
    try:
        wait_for(ready, proc)
        for extra in ((), ("--force",)):               # --force does not move a live writer's log aside
            r = _sort(model_path, "--audit", log, "--out", tmp_path / "b", *extra, code=2)
            msg = " ".join(r.output.split())
            assert f"pid {proc.pid}" in msg and "another process" in msg
        assert not list(tmp_path.glob("SAME.jsonl.old-*"))
    finally:
        go.touch()
        stdout, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 0, stderr
    assert _summary_text(stdout)["audit"]["ok"]
    res = verify_audit_log(log)
    assert res.ok and res.runs == 1


def _summary_text(text):
    return json.loads(text.strip().splitlines()[-1])


def test_killed_sort_keeps_its_records(model_path, tmp_path):
    log = tmp_path / "LOG.jsonl"
    proc, _, _ = patched_run(["walnut", "sort", "--simulate", "--seconds", "5", "--model", model_path,
                              "--audit", log, "--out", tmp_path / "a", "--json"], "kill", tmp_path)
    proc.communicate(timeout=900)
    assert proc.returncode == -9
    killed = log.read_bytes()
    assert b'"type":"decision"' in killed
    assert not verify_audit_log(log).ok and verify_audit_log(log, live=True).ok
    _sort(model_path, "--audit", log, "--out", tmp_path / "a", code=2)
    _sort(model_path, "--audit", log, "--force", "--out", tmp_path / "a")
    assert (tmp_path / "LOG.jsonl.old-001").read_bytes() == killed


def test_forged_model_is_refused_unless_allowed(model_path, tmp_path):
    forged = forge_model(model_path, tmp_path / "forged.skops")
    r = _sort(forged, "--out", tmp_path / "runs", code=2)
    assert "edited" in r.output and "--allow-unsigned" in r.output
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").iterdir())
    s = _summary(_sort(forged, "--out", tmp_path / "runs", "--allow-unsigned"))
    assert s["model_signature"]["signature"] == "invalid"
    start = json.loads(Path(s["audit_log"]).read_text().splitlines()[0])
    assert start["_audit"] == "run-start" and start["info"]["model_signature"]["signature"] == "invalid"
    # the genuine model: its signer is in the summary and the signed run start
    s = _summary(_sort(model_path, "--out", tmp_path / "runs"))
    start = json.loads(Path(s["audit_log"]).read_text().splitlines()[0])
    assert s["model_signature"]["signature"] == "valid" and s["model_signature"]["signer"]
    assert start["info"]["model_signature"]["signer"] == s["model_signature"]["signer"]


def test_model_of_another_signer_needs_its_key(model, tmp_path):
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from foodvision.io.signing import write_public_key

    other = Ed25519PrivateKey.generate()
    p = model.save(tmp_path / "other.skops", key=other)
    r = _sort(p, "--out", tmp_path / "runs", code=2)
    assert "not trusted" in r.output
    pub = write_public_key(other, tmp_path / "other.pub")
    s = _summary(_sort(p, "--out", tmp_path / "runs", "--trusted-key", pub))
    assert s["model_signature"]["signature"] == "valid"
    unsigned = model.save(tmp_path / "unsigned.skops", key=None)
    assert "not signed" in _sort(unsigned, "--out", tmp_path / "runs", code=2).output
    shutil.rmtree(tmp_path / "runs")
