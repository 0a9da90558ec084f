"""Protocol trials, archive re-inspection and texture features on a real Dask LocalCluster.

Each distributed result must equal the local one value for value; a worker killed
mid-run changes nothing; a bad input is reported by name while the others finish.
"""

import json
import os
import signal

import numpy as np
import pytest
from click.testing import CliRunner

from foodvision.cluster import TaskFailure, map_ordered, open_client


def _square(x, offset):
    if x == 3:
        raise ValueError("three is a bad input")
    return x * x + offset


def test_map_ordered_keeps_order_sends_shared_once_and_names_a_bad_input(client):
    out = map_ordered(client, _square, [5, 1, 3, 2], shared=(10,), errors="collect")
    assert out[0] == 35 and out[1] == 11 and out[3] == 14
    assert isinstance(out[2], TaskFailure) and out[2].index == 2 and "three is a bad input" in out[2].error
    with pytest.raises(RuntimeError, match=r"item 2 \(3\).*three is a bad input"):
        map_ordered(client, _square, [5, 1, 3, 2], shared=(10,))
    seen = []
    assert map_ordered(client, _square, [], progress=lambda d, t: seen.append((d, t))) == []
    assert seen == [(0, 0)]


def test_options_are_validated():
    with pytest.raises(ValueError, match="not both"):
        with open_client("tcp://127.0.0.1:1", 2):
            pass
    with pytest.raises(ValueError, match="n_workers"):
        with open_client(n_workers=0):
            pass
    with open_client() as c:
        assert c is None


def test_unreachable_scheduler_is_a_clear_error():
    from foodvision.cluster import ClusterError

    with pytest.raises(ClusterError, match="cannot reach the Dask scheduler"):
        with open_client("tcp://127.0.0.1:9", timeout_s=1.0):
            pass


def _protocol_inputs():
    from foodvision.sim.walnut import GeneratorConfig
    from foodvision.walnut.dataset import synthesize
    from foodvision.walnut.protocol import ProtocolConfig

    counts = {"light_meat": 8, "dark_meat": 8, "shell_inner": 8, "shell_outer": 8}
    ds = synthesize(5, GeneratorConfig(counts=counts))
    F, y = ds.features(), ds.y
    return F, y, ProtocolConfig(n_trials=6, n_top=3, families=False, C_grid=(1.0, 10.0), g_grid=(1.0,))


def _strip(res):
    return json.dumps({k: v for k, v in res.items() if k != "seconds"}, sort_keys=True, default=float)


def test_protocol_on_the_cluster_equals_the_local_run_even_when_a_worker_is_killed(client):
    from foodvision.walnut.protocol import evaluate

    F, y, cfg = _protocol_inputs()
    local = evaluate(F, y, config=cfg, seed=3)
    assert _strip(evaluate(F, y, config=cfg, seed=3, client=client)) == _strip(local)

    pids = list(client.run(os.getpid).values())
    killed = []

    def kill_one(done, total):       # first trial back: kill a worker that still has trials to run
        if done and not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

    res = evaluate(F, y, config=cfg, seed=3, client=client, progress=kill_one)
    assert killed
    assert _strip(res) == _strip(local)
    client.wait_for_workers(2, timeout=60)     # the nanny restarted the killed worker


def _comparable(summary):
    drop = {"wall_seconds", "cpu_seconds", "realtime_factor", "max_belt_speed_m_s", "output", "report", "audit"}
    return {k: v for k, v in summary.items() if k not in drop}


def _records(log):
    import json

    return [{k: v for k, v in json.loads(ln).items() if k not in ("prev", "hash", "sig")}
            for ln in log.read_text().splitlines() if '"_audit"' not in ln]


def test_archive_inspect_equals_rig_inspect_on_each_recording(client, archive, tmp_path):
    from foodvision.archive import inspect_archive
    from foodvision.xray.run import inspect_recording

    recs, rigfile = archive
    doc = inspect_archive(recs, rigfile, tmp_path / "dist", client=client, report_html=False)
    assert doc["failures"] == [] and doc["workers"] == 2 and doc["audit_ok"]
    for rec, s in zip(recs, doc["recordings"]):
        ref = inspect_recording(rec, rigfile, tmp_path / "ref" / rec.name, report=False)
        assert _comparable(s) == _comparable(ref)
        dist, local = tmp_path / "dist" / rec.name, tmp_path / "ref" / rec.name
        assert (dist / "products.json").read_bytes() == (local / "products.json").read_bytes()
        # the same records; the signed run markers around them (pid, host, times) are the run's own
        assert _records(dist / "audit.jsonl") == _records(local / "audit.jsonl")
        assert s["audit"]["ok"] and ref["audit"]["ok"] and s["audit"]["records"] == ref["audit"]["records"]
    # merged counts are the pooled counts of the recordings
    n_bone = sum(s["detection"]["bone"]["n"] for s in doc["recordings"])
    assert doc["detection"]["bone"]["n"] == n_bone
    assert doc["products"] == sum(s["products"] for s in doc["recordings"])
    assert (tmp_path / "dist" / "archive.json").exists()


def test_archive_inspect_names_a_bad_recording_and_finishes_the_others(client, archive, tmp_path):
    from foodvision.archive.cli import archive as archive_cmd

    recs, rigfile = archive
    bad = tmp_path / "not-a-recording"
    bad.mkdir()
    addr = client.scheduler.address
    res = CliRunner().invoke(archive_cmd, ["inspect", str(recs[0]), str(bad), "--rig", str(rigfile), "--out",
                                           str(tmp_path / "o"), "--no-report", "--json", "--scheduler", addr])
    assert res.exit_code == 1, res.output
    doc = json.loads(res.output)
    assert len(doc["recordings"]) == 1 and doc["recordings"][0]["output"].endswith(recs[0].name)
    assert [f["recording"] for f in doc["failures"]] == [str(bad)]
    res = CliRunner().invoke(archive_cmd, ["inspect", str(recs[0]), "--rig", str(rigfile), "--out",
                                           str(tmp_path / "o"), "--scheduler", addr, "--dask", "2"])
    assert res.exit_code != 0 and "not both" in res.output


def test_texture_features_on_the_cluster_equal_the_local_csv(client, tmp_path):
    from PIL import Image

    from foodvision.texture.cli import texture

    rng = np.random.default_rng(0)
    paths = []
    for i in range(70):       # more than one chunk of 64
        img = (rng.random((48, 48)) * 200 + 20).astype(np.uint8)
        p = tmp_path / "img" / f"frag-{i:03d}.png"
        p.parent.mkdir(exist_ok=True)
        Image.fromarray(img).save(p)
        paths.append(p)
    (tmp_path / "img" / "frag-999.png").write_bytes(b"not a png")
    args = ["features", str(tmp_path / "img"), "--features", "histogram,wavelet", "--json"]
    local = CliRunner().invoke(texture, [*args, "--out", str(tmp_path / "local.csv")])
    dist = CliRunner().invoke(texture, [*args, "--out", str(tmp_path / "dist.csv"), "--scheduler",
                                        client.scheduler.address])
    assert local.exit_code == 0 and dist.exit_code == 0, dist.output
    a, b = (tmp_path / "local.csv").read_text(), (tmp_path / "dist.csv").read_text()
    assert a == b
    rows = a.splitlines()
    assert len(rows) == 72 and "frag-999.png,error:" in rows[-1]


def test_archive_inspect_writes_every_recording_to_the_results_database(client, archive, tmp_path):
    """``archive inspect --db``: each recording is one run of the database, its rows equal its audit log."""
    pytest.importorskip("sqlalchemy")
    from foodvision.archive.cli import archive as archive_cmd
    from foodvision.records.verify import verify_records

    recs, rigfile = archive
    db = tmp_path / "results.sqlite"
    res = CliRunner().invoke(archive_cmd, ["inspect", *map(str, recs), "--rig", str(rigfile), "--out",
                                           str(tmp_path / "o"), "--no-report", "--json", "--scheduler",
                                           client.scheduler.address, "--db", str(db), "--lot", "L-1"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    for s in doc["recordings"]:
        r = s["records"]
        assert r["written"] == r["decisions"] == s["products"] and r["pending"] == 0
        check = verify_records(s["audit"]["path"], str(db))
        assert check.ok and check.run_id == r["run_id"], check.to_dict()
    res = CliRunner().invoke(archive_cmd, ["inspect", str(recs[0]), "--rig", str(rigfile), "--out",
                                           str(tmp_path / "o2"), "--lot", "L-1"])
    assert res.exit_code == 2 and "without --db" in res.output
