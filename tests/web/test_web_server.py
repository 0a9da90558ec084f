"""The live server for real on 127.0.0.x: access token, read-only, per-server registries, /metrics during a run."""

import logging
import os
import threading

import pytest
from webtools import get, prometheus, state, wait_for

from foodvision.web.server import TOKEN_ENV, LiveServer


def test_loopback_needs_no_token_and_the_page_is_read_only():
    with LiveServer("127.0.0.1", 0) as live:
        base = live.url
        code, hdr, body = get(base)
        assert code == 200 and b'data-metric' in body and hdr["content-type"].startswith("text/html")
        for path in ("static/app.js", "static/style.css", "state.json", "metrics"):
            assert get(base + path)[0] == 200, path
        assert b"cdn" not in get(base)[2].lower() and b"http" not in get(base + "static/app.js")[2]
        for method in ("POST", "PUT", "DELETE", "PATCH"):
            code, hdr, _ = get(base + "state.json", method=method)
            assert code == 405 and hdr["allow"] == "GET, HEAD"
        assert state(base)["state"] == "waiting"


def test_another_interface_refuses_every_request_without_the_token():
    """127.0.0.2 is loopback (the test never leaves the machine) but is not 127.0.0.1: the rule treats it as
    another interface, so it needs public=True and a token."""
    with pytest.raises(ValueError, match="--serve-public"):
        LiveServer("127.0.0.2", 0)
    with pytest.raises(ValueError, match="access token"):
        LiveServer("127.0.0.2", 0, public=True)
    with LiveServer("127.0.0.2", 0, public=True, token="s3cret-t0ken") as live:
        base = f"http://127.0.0.2:{live.port}/"
        assert live.url == base + "?token=s3cret-t0ken"
        for path in ("", "state.json", "metrics", "events", "static/app.js", "strip.png"):
            assert get(base + path, timeout=5)[0] == 401, path
            assert get(base + path, {"Authorization": "Bearer wrong"}, timeout=5)[0] == 401, path
            assert get(base + path + "?token=wrong", timeout=5)[0] == 401, path
        ok = {"Authorization": "Bearer s3cret-t0ken"}
        assert get(base + "state.json", ok)[0] == 200
        assert get(base + "metrics", ok)[0] == 200
        code, hdr, _ = get(base + "?token=s3cret-t0ken")
        assert code == 200 and "foodvision_token=s3cret-t0ken" in hdr["set-cookie"]
        assert "HttpOnly" in hdr["set-cookie"]
        assert get(base + "state.json", {"Cookie": "foodvision_token=s3cret-t0ken"})[0] == 200
        # commands: refused without the token (401) and, read-only, with it (405)
        assert get(base + "state.json", method="POST")[0] == 401
        assert get(base + "state.json", ok, method="POST")[0] == 405


def test_the_token_may_come_from_the_environment(monkeypatch):
    monkeypatch.setenv(TOKEN_ENV, "from-env")
    with LiveServer("127.0.0.2", 0, public=True) as live:
        base = f"http://127.0.0.2:{live.port}/"
        assert get(base + "state.json")[0] == 401
        assert get(base + "state.json", {"Authorization": "Bearer from-env"})[0] == 200


def test_each_server_has_its_own_registry():
    from prometheus_client import REGISTRY

    with LiveServer() as a, LiveServer() as b:
        assert a.port != b.port
        assert prometheus(a.url)[("foodvision_line_state", (("line", "none"), ("state", "waiting")))] == 1.0
        assert prometheus(b.url)
    assert not [m for m in REGISTRY.collect() if m.name.startswith("foodvision")]


def _summary_metrics(summary):
    """The counters of /metrics that must equal the walnut summary."""
    lab = (("line", "walnut"),)
    exp = {(f"foodvision_walnut_{k}_total", lab): summary[k]
           for k in ("fragments", "shells", "shell_escapes", "meats", "meat_lost", "mistimed_rejects", "jets",
                     "truth_fragments", "shells_ejected", "meat_kept", "off_centre_jets", "decisions_logged")}
    exp[("foodvision_decisions_total", (("decision", "reject"), ("line", "walnut")))] = summary["rejected"]
    exp[("foodvision_decisions_total", (("decision", "accept"), ("line", "walnut")))] = summary["accepted"]
    for r, n in summary["reject_reasons"].items():
        exp[("foodvision_rejects_total", (("line", "walnut"), ("reason", r)))] = n
    exp[("foodvision_walnut_fragments_per_second", lab)] = summary["fragments_per_s"]
    exp[("foodvision_realtime_factor", lab)] = summary["realtime_factor"]
    return exp


def _page_in_child(**kw):
    from foodvision.web.process import LivePage

    return LivePage(**kw)


@pytest.mark.parametrize("serve", [LiveServer, _page_in_child], ids=["thread", "child-process"])
def test_metrics_scraped_during_a_walnut_run_match_its_summary(model, tmp_path, caplog, serve):
    from foodvision.io.audit import AuditLog
    from foodvision.sorter.simulate import simulate_sort

    scrapes, stop = [], threading.Event()
    caplog.set_level(logging.INFO, logger="foodvision.web")
    with serve(run_id="run-metrics") as live:
        def scrape():
            while not stop.is_set() and len(scrapes) < 500:
                scrapes.append(prometheus(live.url))
                stop.wait(0.2)

        t = threading.Thread(target=scrape)
        t.start()
        try:
            with AuditLog(tmp_path / "audit.jsonl") as audit:
                summary = simulate_sort(2.0, 2, model, audit=audit, observers=[live.observer])
            assert live.wait_finished(10)
        finally:
            stop.set()
            t.join(30)
        final = prometheus(live.url)
        figures = state(live.url)["figures"]
    assert figures["fragments"] == summary["fragments"] and figures["rejected"] == summary["rejected"]
    if serve is not LiveServer:
        assert live.observer.dropped == 0 and live.observer.lost == 0 and live.observer.exitcode == 0
        assert not os.path.exists(f"/proc/{live.pid}"), "the serving process was reaped"
    key = ("foodvision_walnut_fragments_total", (("line", "walnut"),))
    seen = [s[key] for s in scrapes if key in s]
    assert len(seen) >= 2 and seen == sorted(seen), "counters scraped during the run only grow"
    assert any(v < summary["fragments"] for v in seen), "some scrapes happened while the line was running"
    for k, v in _summary_metrics(summary).items():
        assert final[k] == pytest.approx(v), k
    assert final[("foodvision_line_state", (("line", "walnut"), ("state", "finished")))] == 1.0
    # every decision's latency is in the histogram
    inf = final[("foodvision_walnut_decision_latency_seconds_bucket", (("le", "+Inf"), ("line", "walnut")))]
    assert inf == final[("foodvision_walnut_decision_latency_seconds_count", (("line", "walnut"),))]
    assert inf == summary["fragments"]
    # structured logs of the state changes carry the run id
    recs = [r for r in caplog.records if r.name.startswith("foodvision.web")]
    msgs = [r.getMessage() for r in recs]
    assert any("run-metrics started" in m for m in msgs) and any("run-metrics finished" in m for m in msgs)
    assert any("-> finished" in m for m in msgs)
    assert all(getattr(r, "run_id", None) == "run-metrics" for r in recs if "run-metrics" in r.getMessage())
    fail_safe = {k for k in summary["reject_reasons"] if k != "shell"}
    for k in fail_safe:
        assert any(f"fail-safe reject: {k}" in m for m in msgs), k


def test_several_browsers_at_once_each_get_the_stream():
    import socket

    with LiveServer() as live:
        socks = []
        for _ in range(3):
            s = socket.create_connection(("127.0.0.1", live.port), timeout=5)
            s.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            socks.append(s)
        assert wait_for(lambda: live.clients == 3, 10)
        for s in socks:
            data = b""
            while b"event: frame" not in data and len(data) < 100_000:
                chunk = s.recv(4096)
                if not chunk:
                    break
                data += chunk
            assert b"text/event-stream" in data and b"event: frame" in data
            s.close()
        assert wait_for(lambda: live.clients == 0, 10)
