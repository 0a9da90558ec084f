import json

import pytest
from click.testing import CliRunner

from foodvision.cli import main
from foodvision.io import AuditLog, atomic_write_json, verify_audit_log
from foodvision.io.audit import MARKER, data_records


def _log(path, n=5):
    with AuditLog(path) as log:
        for i in range(n):
            log.append({"tick": i, "decision": "reject", "score": 0.5 + i})
    return path


def test_chain_verifies_and_continues(tmp_path):
    p = _log(tmp_path / "a.jsonl")
    res = verify_audit_log(p)
    assert res.ok and res.n_records == 5
    with AuditLog(p) as log:  # continue an existing chain
        log.append({"tick": 99})
    assert verify_audit_log(p).n_records == 6


@pytest.mark.parametrize("attack", ["alter", "delete", "swap", "insert", "torn"])
def test_tampering_is_detected(tmp_path, attack):
    p = _log(tmp_path / "a.jsonl")
    lines = p.read_text().splitlines(keepends=True)
    if attack == "alter":
        rec = json.loads(lines[2])
        rec["decision"] = "accept"
        lines[2] = json.dumps(rec, sort_keys=True, separators=(",", ":")) + "\n"
    elif attack == "delete":
        del lines[1]
    elif attack == "swap":
        lines[1], lines[2] = lines[2], lines[1]
    elif attack == "insert":
        lines.insert(3, lines[3])
    elif attack == "torn":
        lines[-1] = lines[-1][:-10]
    p.write_text("".join(lines))
    res = verify_audit_log(p)
    assert not res.ok
    expected = {"alter": 3, "delete": 2, "swap": 2, "insert": 5, "torn": 7}[attack]  # line 1: run start; 7: run end
    assert res.first_bad_line == expected
    with pytest.raises(ValueError, match="broken"):
        AuditLog(p)


def test_cli_verify(tmp_path):
    p = _log(tmp_path / "a.jsonl")
    r = CliRunner().invoke(main, ["audit", "verify", str(p), "--json"])
    assert r.exit_code == 0 and json.loads(r.output)["ok"]
    p.write_text(p.read_text().replace('"tick":1', '"tick":7'))
    r = CliRunner().invoke(main, ["audit", "verify", str(p)])
    assert r.exit_code == 1 and "BROKEN at line 3" in r.output  # line 1 is the run start


def test_atomic_write_refuses_overwrite(tmp_path):
    p = tmp_path / "x.json"
    atomic_write_json(p, {"a": 1})
    with pytest.raises(FileExistsError, match="overwrite"):
        atomic_write_json(p, {"a": 2})
    atomic_write_json(p, {"a": 2}, overwrite=True)
    assert json.loads(p.read_text()) == {"a": 2}
    assert [f.name for f in tmp_path.iterdir()] == ["x.json"]  # no temporary left behind


def test_new_run_dir_never_reuses(tmp_path):
    from foodvision.io.atomic import new_run_dir

    a, b = new_run_dir(tmp_path / "runs"), new_run_dir(tmp_path / "runs")
    assert (a.name, b.name) == ("run-001", "run-002")
    a.rmdir()  # a gap is reused only when free
    assert new_run_dir(tmp_path / "runs").name == "run-001"


def test_atomic_write_npz_round_trip_and_refusal(tmp_path):
    import numpy as np

    from foodvision.io.atomic import atomic_write_npz

    p = tmp_path / "t.npz"
    arrays = {"path": np.arange(3.0), "overwrite": np.ones(2)}  # keys that look like parameters
    atomic_write_npz(p, arrays)
    with np.load(p) as z:
        assert sorted(z.files) == ["overwrite", "path"] and z["path"].tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(FileExistsError):
        atomic_write_npz(p, arrays)


@pytest.mark.parametrize("fsync, mode", [("each", "each"), (True, "each"), ("close", "close"), (False, "close"),
                                         ("background", "background")])
def test_every_fsync_policy_writes_the_same_chain(tmp_path, fsync, mode):
    p = tmp_path / f"{mode}-{fsync}.jsonl"
    with AuditLog(p, fsync=fsync) as log:
        assert log.sync_mode == mode and log.fsync == (mode == "each")
        log.extend([{"tick": i} for i in range(3)])
        log.request_sync()
        log.append({"tick": 3})
    res = verify_audit_log(p)
    assert res.ok and res.n_records == 4
    ref = tmp_path / "ref.jsonl"
    with AuditLog(ref) as log:
        log.extend([{"tick": i} for i in range(3)])
        log.append({"tick": 3})
    # the same data records (the signed run markers carry their time, so only they may differ)
    def data(path):
        return [{k: v for k, v in json.loads(ln).items() if k not in ("prev", "hash", "sig")}
                for ln in path.read_text().splitlines() if '"_audit"' not in ln]

    assert data(p) == data(ref) and len(data(p)) == 4
    ref.unlink()


def test_background_fsync_runs_in_its_own_thread_and_stops_at_close(tmp_path):
    import threading
    import time

    p = tmp_path / "bg.jsonl"
    log = AuditLog(p, fsync="background")
    assert any(t.name == "audit-fsync" for t in threading.enumerate())
    log.append({"tick": 1})
    log.request_sync()
    deadline = time.monotonic() + 30.0          # bounded wait for the thread to serve the request
    while log.background_syncs == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert log.background_syncs >= 1
    log.close()
    assert log.background_syncs >= 2            # the last fsync at close
    assert not any(t.name == "audit-fsync" and t.is_alive() for t in threading.enumerate())
    log.request_sync()                          # after close: nothing to do, no error
    assert verify_audit_log(p).ok


@pytest.mark.parametrize("fsync", ["each", "close"])
def test_other_policies_start_no_thread_and_count_no_background_sync(tmp_path, fsync):
    import threading

    before = {t.ident for t in threading.enumerate()}
    with AuditLog(tmp_path / "a.jsonl", fsync=fsync) as log:
        log.append({"tick": 1})
        log.request_sync()
        assert log.background_syncs == 0
        assert not [t for t in threading.enumerate() if t.ident not in before and t.name == "audit-fsync"]


@pytest.mark.parametrize("bad", ["always", "", 1, None])
def test_unknown_fsync_policy_is_named(tmp_path, bad):
    with pytest.raises(ValueError, match="fsync must be one of"):
        AuditLog(tmp_path / "a.jsonl", fsync=bad)
    assert not (tmp_path / "a.jsonl").exists()


def test_data_records_are_what_two_runs_logged_alike(tmp_path):
    recs = [{"type": "decision", "id": i, "score": 0.5 * i} for i in range(3)]
    for name in ("a.jsonl", "b.jsonl"):
        with AuditLog(tmp_path / name, fsync=False) as log:
            log.extend(recs)
    lines = (tmp_path / "a.jsonl").read_text().splitlines()
    assert len(lines) == 5 and all(MARKER in json.loads(x) for x in (lines[0], lines[-1]))  # run start, run end
    assert data_records(tmp_path / "a.jsonl") == data_records(tmp_path / "b.jsonl") == recs
