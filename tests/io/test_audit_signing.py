"""Signed audit logs: forgeries, cut logs, key handling, one writer per log (real processes, kill -9)."""

import json
import os
import signal
import subprocess
import sys

import pytest
from click.testing import CliRunner
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from foodvision.cli import main
from foodvision.io.audit import GENESIS, AuditLog, _canonical, _digest, move_aside, public_key_file, verify_audit_log
from foodvision.io.lock import LockedError, WriterLock
from foodvision.io.signing import fingerprint, load_or_create_key, public_key_hex, read_public_keys

SRC = os.path.join(os.path.dirname(__file__), "..", "..", "src")


def _log(path, n=20, key="default", batch=1):
    with AuditLog(path, fsync=False, key=key) as log:
        for i in range(0, n, batch):
            log.extend([{"tick": j, "decision": "reject", "score": 0.5 + j} for j in range(i, min(n, i + batch))])
    return path


def _rechain(lines, strip_sigs=False):
    """Recompute every hash with the log's own algorithm (what a forger with the file can do)."""
    out, prev = [], GENESIS
    for line in lines:
        body = json.loads(line)
        body.pop("hash")
        sig = body.pop("sig", None)
        body["prev"] = prev
        h = _digest(prev, body)
        body["hash"] = h
        if sig is not None and not strip_sigs:
            body["sig"] = sig
        out.append(_canonical(body) + "\n")
        prev = h
    return out


def test_signed_log_verifies_with_markers(tmp_path):
    p = _log(tmp_path / "a.jsonl")
    lines = p.read_text().splitlines()
    first, last = json.loads(lines[0]), json.loads(lines[-1])
    assert first["_audit"] == "run-start" and last["_audit"] == "run-end"
    assert last["records"] == 20 and last["head"] == json.loads(lines[-2])["hash"]
    res = verify_audit_log(p)
    assert res.ok and res.signed and res.ended and res.n_records == 20 and res.key_source == "beside"
    assert not res.trusted
    pub = read_public_keys(public_key_file(p))
    assert res.signers == [fingerprint(pub[0])]
    assert verify_audit_log(p, public_keys=pub).trusted


def test_rechained_forgery_fails_and_names_the_line(tmp_path):
    p = _log(tmp_path / "a.jsonl")
    lines = p.read_text().splitlines(keepends=True)
    for i in range(3, 8):                      # 5 rejects rewritten as accepts (data lines 4..8)
        body = json.loads(lines[i])
        body["decision"] = "accept"
        lines[i] = json.dumps(body) + "\n"
    p.write_text("".join(_rechain(lines)))
    res = verify_audit_log(p)
    assert not res.ok and res.first_bad_line == 4 and "signature" in res.reason
    r = CliRunner().invoke(main, ["audit", "verify", str(p)])
    assert r.exit_code == 1 and "BROKEN at line 4" in r.output


def test_rechained_forgery_without_signatures_is_unsigned(tmp_path):
    p = _log(tmp_path / "a.jsonl")
    lines = [ln for ln in p.read_text().splitlines(keepends=True) if '"_audit"' not in ln]
    p.write_text("".join(_rechain(lines, strip_sigs=True)))
    public_key_file(p).unlink()
    res = verify_audit_log(p)
    assert not res.ok and "unsigned" in res.reason
    assert verify_audit_log(p, allow_unsigned=True).ok     # the former format, accepted only on request
    r = CliRunner().invoke(main, ["audit", "verify", str(p)])
    assert r.exit_code == 1 and "--allow-unsigned" in r.output


def test_forger_resigning_with_own_key_fails_against_the_trusted_key(tmp_path):
    p = _log(tmp_path / "a.jsonl")
    trusted = read_public_keys(public_key_file(p))
    lines = p.read_text().splitlines()
    p.unlink()
    public_key_file(p).unlink()
    mallory = Ed25519PrivateKey.generate()
    with AuditLog(p, fsync=False, key=mallory) as log:     # rewrite the whole log with another key
        for line in lines:
            body = json.loads(line)
            if "_audit" not in body:
                body.pop("prev"), body.pop("hash"), body.pop("sig", None)
                log.append({**body, "decision": "accept"})
    # consistent with itself (and with the key the forger put beside it) ...
    assert verify_audit_log(p).ok
    # ... but not signed by the writer's key
    res = verify_audit_log(p, public_keys=trusted)
    assert not res.ok and res.first_bad_line == 1 and "not by the trusted keys" in res.reason
    pubfile = tmp_path / "writer.pub"
    pubfile.write_text(trusted[0] + "\n")
    r = CliRunner().invoke(main, ["audit", "verify", str(p), "--public-key", str(pubfile)])
    assert r.exit_code == 1 and "BROKEN at line 1" in r.output


@pytest.mark.parametrize("cut", ["after-200", "one-record", "empty", "no-run-end"])
def test_cut_logs_fail(tmp_path, cut):
    p = _log(tmp_path / "a.jsonl", n=300, batch=7)
    lines = p.read_text().splitlines(keepends=True)
    keep = {"after-200": 201, "one-record": 1, "empty": 0, "no-run-end": len(lines) - 1}[cut]
    p.write_text("".join(lines[:keep]))
    res = verify_audit_log(p)
    assert not res.ok
    if cut == "empty":
        assert res.first_bad_line == 1 and "empty" in res.reason
    else:
        assert "no run end" in res.reason and res.first_bad_line == keep + 1
        live = verify_audit_log(p, live=True)        # a running log: fine, its unsigned tail is reported
        assert live.ok and not live.ended
        assert live.unsigned_tail == {"after-200": 200 % 7, "one-record": 0, "no-run-end": 0}[cut]
        r = CliRunner().invoke(main, ["audit", "verify", str(p), "--live"])
        assert r.exit_code == 0 and "OK" in r.output


def test_removed_run_end_between_runs_fails(tmp_path):
    p = _log(tmp_path / "a.jsonl", n=5)
    _log(p, n=5)                          # a second run appended
    lines = p.read_text().splitlines(keepends=True)
    assert sum('"run-end"' in ln for ln in lines) == 2
    del lines[6]                          # the first run's end
    p.write_text("".join(_rechain(lines)))
    res = verify_audit_log(p)
    assert not res.ok and res.first_bad_line == 7


def test_repeated_runs_keep_records_and_key_file_is_private(tmp_path):
    key = tmp_path / "keys" / "signing.key"
    p = _log(tmp_path / "a.jsonl", n=4, key=key)
    assert (os.stat(key).st_mode & 0o777) == 0o600
    assert (os.stat(public_key_file(p)).st_mode & 0o777) == 0o644 & ~_umask()
    _log(p, n=3, key=key)
    res = verify_audit_log(p)
    assert res.ok and res.runs == 2 and res.n_records == 7
    os.chmod(key, 0o644)
    with pytest.raises(ValueError, match="chmod 600"):
        AuditLog(tmp_path / "b.jsonl", key=key)


def test_unsigned_writer_cannot_continue_a_signed_log(tmp_path):
    p = _log(tmp_path / "a.jsonl", n=2)
    with pytest.raises(ValueError, match="signed"):
        AuditLog(p, key=None)


def test_move_aside_keeps_every_record(tmp_path):
    p = _log(tmp_path / "a.jsonl", n=3)
    text = p.read_text()
    dest = move_aside(p)
    assert not p.exists() and dest.read_text() == text and dest.name == "a.jsonl.old-001"
    assert verify_audit_log(dest).ok          # its public key moved along
    _log(p, n=1)
    assert move_aside(p).name == "a.jsonl.old-002"


def test_key_created_once_under_a_race(tmp_path):
    path = tmp_path / "k" / "signing.key"
    a, _, created_a = load_or_create_key(path)
    b, _, created_b = load_or_create_key(path)
    assert created_a and not created_b and public_key_hex(a) == public_key_hex(b)


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


_HOLDER = """
import sys, time
from foodvision.io.audit import AuditLog
log = AuditLog(sys.argv[1], fsync="each")
for i in range(5):
    log.append({"tick": i, "decision": "reject"})
print("ready", flush=True)
time.sleep(60)
"""


def _start_holder(path):
    env = {**os.environ, "PYTHONPATH": os.path.abspath(SRC)}
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(path)], stdout=subprocess.PIPE, env=env, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def test_second_writer_is_refused_and_dead_writers_lock_is_taken_over(tmp_path, caplog):
    p = tmp_path / "audit.jsonl"
    proc = _start_holder(p)
    try:
        with pytest.raises(LockedError, match=f"pid {proc.pid}") as info:
            AuditLog(p)
        assert info.value.holder["pid"] == proc.pid
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    # the killed writer's records are kept; its lock file is stale and taken over, and said so
    assert (tmp_path / "audit.jsonl.lock").exists()
    with caplog.at_level("WARNING", logger="foodvision.io.lock"), AuditLog(p) as log:
        assert log.previous_run == "interrupted" and log.count == 5
        log.append({"tick": 5, "decision": "reject"})
    assert any("stale lock" in r.message and str(proc.pid) in r.getMessage() for r in caplog.records)
    assert not (tmp_path / "audit.jsonl.lock").exists()
    res = verify_audit_log(p)
    assert res.ok and res.runs == 2 and res.n_records == 6
    assert any("interrupted" in w for w in res.warnings)
    start2 = [json.loads(ln) for ln in p.read_text().splitlines() if '"run-start"' in ln][1]
    assert start2["previous_run"] == "interrupted" and start2["stale_lock_taken_over"]["pid"] == proc.pid


def test_two_real_writers_at_once_never_interleave(tmp_path):
    """Writers started at the same moment: one writes, the other is refused; the log always verifies."""
    p = tmp_path / "audit.jsonl"
    code = ("import sys\nfrom foodvision.io.audit import AuditLog\nfrom foodvision.io.lock import LockedError\n"
            "try:\n    log = AuditLog(sys.argv[1], fsync=False)\nexcept LockedError:\n    sys.exit(3)\n"
            "for i in range(2000):\n    log.append({'tick': i})\nlog.close()\n")
    env = {**os.environ, "PYTHONPATH": os.path.abspath(SRC)}
    procs = [subprocess.Popen([sys.executable, "-c", code, str(p)], env=env) for _ in range(2)]
    codes = sorted(pr.wait(timeout=120) for pr in procs)
    assert codes in ([0, 0], [0, 3])
    res = verify_audit_log(p)
    assert res.ok and res.n_records == 2000 * codes.count(0)


def test_writer_lock_names_holder_in_file(tmp_path):
    target = tmp_path / "out"
    with WriterLock(target, "inspection folder") as lk:
        h = json.loads((tmp_path / "out.lock").read_text())
        assert h["pid"] == os.getpid() and h == lk.holder
        with pytest.raises(LockedError):    # a second lock in the same process is another open file: refused
            WriterLock(target).acquire()
    assert not (tmp_path / "out.lock").exists()


def test_open_audit_log_never_deletes(tmp_path):
    from foodvision.io.audit import open_audit_log

    p = _log(tmp_path / "a.jsonl", n=3)
    torn = p.read_text()[:-5]                         # a power failure tore the last line
    p.write_text(torn)
    for existing in ("append", "refuse"):
        with pytest.raises(ValueError, match="broken at line"):
            open_audit_log(p, existing=existing)
    assert p.read_text() == torn and not (tmp_path / "a.jsonl.lock").exists()
    with open_audit_log(p, existing="append", force=True) as log:
        assert log.moved_aside == tmp_path / "a.jsonl.old-001"
    assert (tmp_path / "a.jsonl.old-001").read_text() == torn and verify_audit_log(p).ok
    with pytest.raises(FileExistsError, match="--force"):
        open_audit_log(p, existing="refuse")
    with open_audit_log(p, existing="append") as log:   # continued: a second run
        log.append({"tick": 1})
    assert verify_audit_log(p).runs == 2
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    with open_audit_log(empty, existing="append") as log:   # an empty file (a failed start) is a new log
        assert log.moved_aside is None
    with pytest.raises(FileNotFoundError, match="does not exist"):
        open_audit_log(tmp_path / "nope" / "a.jsonl")
