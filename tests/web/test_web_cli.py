"""``--serve`` on the run commands, and ``foodvision serve RUN_DIR`` for a finished run."""

import json
import threading

from click.testing import CliRunner
from procs import children
from webtools import get, state

from foodvision.cli import main
from foodvision.web.cli import _replay
from foodvision.web.server import LiveServer


def test_walnut_sort_serves_the_page_and_keeps_its_json(model_path, tmp_path):
    res = CliRunner().invoke(main, ["walnut", "sort", "--simulate", "--seconds", "1", "--model", str(model_path),
                                    "--out", str(tmp_path / "runs"), "--json", "--serve", "127.0.0.1:0"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout.strip().splitlines()[-1])      # stderr (the page's address) may be mixed in
    assert "live page: http://127.0.0.1:" in res.output
    assert s["fragments"] > 0 and (tmp_path / "runs" / "run-001" / "summary.json").is_file()
    assert not [t for t in threading.enumerate() if t.name == "foodvision-web"], "the server stopped"
    assert not children(), "the serving process ended and was reaped"


def test_serving_beyond_loopback_needs_the_flag_and_a_token(model_path, tmp_path, monkeypatch):
    monkeypatch.delenv("FOODVISION_WEB_TOKEN", raising=False)
    base = ["walnut", "sort", "--simulate", "--seconds", "1", "--model", str(model_path), "--out", str(tmp_path)]
    res = CliRunner().invoke(main, base + ["--serve", "0.0.0.0:0"])
    assert res.exit_code == 2 and "--serve-public" in res.output
    res = CliRunner().invoke(main, base + ["--serve", "127.0.0.2:0", "--serve-public"])
    assert res.exit_code == 2 and "access token" in res.output
    res = CliRunner().invoke(main, base + ["--serve", "nowhere"])
    assert res.exit_code == 2 and "HOST:PORT" in res.output


def test_a_finished_walnut_run_is_served_from_its_folder(model_path, tmp_path):
    res = CliRunner().invoke(main, ["walnut", "sort", "--simulate", "--seconds", "1", "--model", str(model_path),
                                    "--out", str(tmp_path), "--json"])
    s = json.loads(res.stdout.strip().splitlines()[-1])      # stderr (the page's address) may be mixed in
    run = tmp_path / "run-001"
    live = LiveServer(run_id=run.name)
    assert _replay(live, run) == "walnut"
    with live:
        f = state(live.url)
        assert f["finished"] and f["state"] == "finished" and f["run_id"] == "run-001"
        for k in ("fragments", "rejected", "accepted", "shells", "shell_escapes", "meat_lost", "realtime_factor"):
            assert f["figures"][k] == s[k], k
        assert sum(f["latency"]["counts"]) == s["fragments"]       # from the audit log's decisions
    res = CliRunner().invoke(main, ["serve", str(run), "--bind", "127.0.0.1:0", "--seconds", "0.3"])
    assert res.exit_code == 0 and "http://127.0.0.1:" in res.output
    res = CliRunner().invoke(main, ["serve", str(tmp_path), "--bind", "127.0.0.1:0", "--seconds", "0.3"])
    assert res.exit_code == 2 and "summary.json" in res.output


def test_rig_inspect_serves_the_page_and_the_result_can_be_served_again(fillet_recording, tmp_path):
    rec, rig = fillet_recording
    out = tmp_path / "insp"
    res = CliRunner().invoke(main, ["rig", "inspect", str(rec), "--rig", str(rig), "--out", str(out), "--no-report",
                                    "--json", "--serve", "127.0.0.1:0"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout.strip().splitlines()[-1])
    assert not children(), "the serving process ended and was reaped"
    live = LiveServer(run_id=out.name)
    assert _replay(live, out) == "poultry"
    with live:
        f = state(live.url)
        assert f["figures"]["products"] == s["products"] and f["figures"]["rejected"] == s["rejected"]
        assert len(f["rejects"]) == min(s["rejected"], 8) and f["strip"]
        for r in f["rejects"]:
            code, hdr, body = get(live.url + r["image"])
            assert code == 200 and hdr["content-type"] == "image/png" and body[:4] == b"\x89PNG"
        code, _, body = get(live.url + f["strip"])
        assert code == 200 and body[:4] == b"\x89PNG"
