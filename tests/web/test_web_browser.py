"""The live page in a real browser (Debian's chromium, headless) during a simulated sort and inspection."""

import json
import shutil

import numpy as np
from webtools import ARTIFACTS, assert_shown_equals, page_metrics, prometheus, summary_value, wait_for

from foodvision.web.server import LiveServer, describe_asset
from foodvision.web.state import FIGURES

_LOADED_IMGS = ("return Array.from(document.querySelectorAll(arguments[0])).filter(function (i) {"
                " return i.complete && i.naturalWidth > 0; }).length")


def _js(driver, script, *args):
    return driver.execute_script(script, *args)


def _open(driver, live):
    driver.get(live.url)
    assert wait_for(lambda: _js(driver, "return document.getElementById('conn').textContent") == "live", 60), \
        "the page did not connect to the live stream"


def _wait_finished(driver, live):
    assert live.wait_finished(15), "the server did not see the end of the run"
    assert wait_for(lambda: _js(driver, "return document.body.getAttribute('data-finished')") == "true", 60), \
        "the page did not show the end of the run"


def _screenshot(driver, tmp_path, name):
    p = tmp_path / name
    driver.save_screenshot(str(p))
    assert p.stat().st_size > 10_000
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shutil.copy(p, ARTIFACTS / name)
    return p


def test_walnut_page_shows_the_runs_summary_and_its_rejects(model, model_path, browser, tmp_path):
    from foodvision.io.audit import AuditLog
    from foodvision.sorter.simulate import simulate_sort

    assets = {"model": describe_asset(model_path, kind="model", sha256=model.sha256)}
    with LiveServer(run_id="walnut-browser", assets=assets) as live:
        _open(browser, live)
        with AuditLog(tmp_path / "audit.jsonl") as audit:
            summary = simulate_sort(3.0, 1, model, audit=audit, observers=[live.observer])
        _wait_finished(browser, live)
        assert _js(browser, "return window.foodvisionFrames") >= 3, "the page was updated during the run"
        shown = page_metrics(browser)
        keys = [k for k, _, _ in FIGURES["walnut"]] + [f"reject_reasons.{k}" for k in summary["reject_reasons"]]
        for k in keys:
            assert k in shown, k
            assert_shown_equals(shown[k], summary_value(summary, k), k)
        assert _js(browser, "return document.getElementById('state').getAttribute('data-state')") == "finished"
        # the last rejects with their fragment crops, scores and nozzles
        n_img = min(summary["rejected"], live.state.n_rejects)
        assert n_img > 0
        assert wait_for(lambda: _js(browser, _LOADED_IMGS, "#rejects img") == n_img, 60), \
            (n_img, _js(browser, _LOADED_IMGS, "#rejects img"), len(live.state.rejects))
        caps = _js(browser, "return Array.from(document.querySelectorAll('#rejects figcaption'))"
                            ".map(function (c) { return c.textContent; })")
        # the run's last rejects (from its audit log), newest first, with their scores and nozzles
        log = [json.loads(x) for x in open(tmp_path / "audit.jsonl")]
        last = [r for r in log if r.get("type") == "decision" and r["decision"] == "reject"][-n_img:][::-1]
        assert [c.split(" ")[0] for c in caps] == [f"#{r['fragment_id']}" for r in last]
        for c, r in zip(caps, last):
            assert r["reason"] in c and "score" in c
            assert (f"nozzles {r['nozzles'][0]}\u2013{r['nozzles'][1]}" if r["nozzles"] else "nozzles none") in c
        # the model in use
        assert _js(browser, "return document.querySelector('#assets dd').getAttribute('data-sha256')") \
            == summary["model_sha256"]
        assert model_path.name in _js(browser, "return document.querySelector('#assets dd').textContent")
        _screenshot(browser, tmp_path, "web-walnut.png")
        assert sum(live.state.latency()["counts"]) == summary["fragments"]


def test_poultry_page_shows_the_inspection_its_rejects_and_the_strip(fillet_recording, browser, tmp_path):
    from threadpoolctl import threadpool_limits

    from foodvision.xray.run import inspect_recording

    rec, rig = fillet_recording
    report = tmp_path / "truth_report" / "index.html"        # a calibration report beside the rig file
    report.parent.mkdir()
    report.write_text("<html><body><h1>calibration report</h1></body></html>")
    assets = {"calibration": describe_asset(rig, kind="calibration", report=report)}
    with LiveServer(run_id="poultry-browser", assets=assets) as live:
        _open(browser, live)
        with threadpool_limits(1):
            summary = inspect_recording(rec, rig, tmp_path / "out", report=False, observers=[live.observer])
        _wait_finished(browser, live)
        shown = page_metrics(browser)
        for k, _, _ in FIGURES["poultry"]:
            if k in summary:
                assert_shown_equals(shown[k], summary[k], k)
        assert shown["accepted"] == str(summary["products"] - summary["rejected"])
        assert int(shown["tick"]) == live.state.status["tick"] <= summary["n_ticks"]
        assert summary["rejected"] >= 1
        n_img = min(summary["rejected"], live.state.n_rejects)
        assert wait_for(lambda: _js(browser, _LOADED_IMGS, "#rejects img") == n_img, 60), \
            (n_img, _js(browser, _LOADED_IMGS, "#rejects img"), len(live.state.rejects))
        # X-ray, range and compensated crops side by side (the newest reject first)
        w, h = _js(browser, "var i = document.querySelector('#rejects img'); return [i.naturalWidth, i.naturalHeight];")
        newest = live.state.rejects[-1]
        with np.load(tmp_path / "out" / "crops" / f"product_{newest['id']:05d}.npz") as z:
            rows, cols = z["A"].shape
        step = -(-rows // 320)
        assert (w, h) == (3 * -(-cols // step) + 8, -(-rows // step)), (w, h, rows, cols)
        assert wait_for(lambda: _js(browser, _LOADED_IMGS, "#strip") == 1, 30), "the compensated strip is shown"
        assert _js(browser, "return document.getElementById('strip-box').hidden") is False
        dd = _js(browser, "return document.querySelector('#assets dd').textContent")
        assert rig.name in dd and assets["calibration"]["sha256"][:16] in dd
        # one script finds and follows the link: the live page may re-render it between a lookup and a click
        follow = ("var a = Array.from(document.querySelectorAll('#assets a')).find(function (x) {"
                  " return x.textContent === 'report'; }); if (!a) { return false; } a.click(); return true;")
        assert _js(browser, follow), "the calibration report link"
        assert wait_for(lambda: "calibration report" in browser.page_source, 30), "the report link"
        browser.back()
        assert wait_for(lambda: _js(browser, "return document.body.getAttribute('data-finished')") == "true", 60), \
            "the page after going back"
        m = prometheus(live.url)
        assert m[("foodvision_poultry_products_total", (("line", "poultry"),))] == summary["products"]
        assert m[("foodvision_decisions_total", (("decision", "reject"), ("line", "poultry")))] == summary["rejected"]
        _screenshot(browser, tmp_path, "web-poultry.png")
