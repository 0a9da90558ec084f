"""The live page in a real browser (Debian's chromium, headless) during a simulated sort and inspection."""

import shutil

from webtools import ARTIFACTS, assert_shown_equals, page_metrics, prometheus, summary_value, wait_for

from foodvision.web.server import LiveServer, describe_asset
from foodvision.web.state import FIGURES

_LOADED_IMGS = ("return Array.from(document.querySelectorAll(arguments[0])).filter(function (i) {"
                " return i.complete && i.naturalWidth > 0; }).length")


def _js(driver, script, *args):
    return driver.execute_script(script, *args)


def _open(driver, live):
    driver.get(live.url)
    assert wait_for(lambda: _js(driver, "return document.getElementById('conn').textContent") == "live", 30)


def _wait_finished(driver, live):
    assert live.wait_finished(15)
    assert wait_for(lambda: _js(driver, "return document.body.getAttribute('data-finished')") == "true", 30)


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
        assert wait_for(lambda: _js(browser, _LOADED_IMGS, "#rejects img") == n_img, 30)
        caps = _js(browser, "return Array.from(document.querySelectorAll('#rejects figcaption'))"
                            ".map(function (c) { return c.textContent; })")
        assert all("score" in c and "nozzles" in c for c in caps)
        last = live.state.rejects[-1]
        assert f"#{last['id']} " in caps[0] and f"{last['nozzles'][0]}\u2013{last['nozzles'][1]}" in caps[0]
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
        assert wait_for(lambda: _js(browser, _LOADED_IMGS, "#rejects img") == n_img, 30)
        # X-ray, range and compensated crops side by side: three panels wide
        w, h = _js(browser, "var i = document.querySelector('#rejects img'); return [i.naturalWidth, i.naturalHeight];")
        assert w > 2 * h
        assert wait_for(lambda: _js(browser, _LOADED_IMGS, "#strip") == 1, 30), "the compensated strip is shown"
        assert _js(browser, "return document.getElementById('strip-box').hidden") is False
        dd = _js(browser, "return document.querySelector('#assets dd').textContent")
        assert rig.name in dd and assets["calibration"]["sha256"][:16] in dd
        browser.find_element("link text", "report").click()
        assert wait_for(lambda: "calibration report" in browser.page_source, 15)
        browser.back()
        assert wait_for(lambda: _js(browser, "return document.body.getAttribute('data-finished')") == "true", 30)
        m = prometheus(live.url)
        assert m[("foodvision_poultry_products_total", (("line", "poultry"),))] == summary["products"]
        assert m[("foodvision_decisions_total", (("decision", "reject"), ("line", "poultry")))] == summary["rejected"]
        _screenshot(browser, tmp_path, "web-poultry.png")
