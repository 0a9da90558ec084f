"""Helpers of the live-page tests: HTTP on 127.0.0.1 with timeouts, reading the page's figures."""

import json
import os
import time
import urllib.error
import urllib.request
from pathlib import Path

from tolerances import TOL

#: where screenshots of the browser tests are kept (ignored by git)
ARTIFACTS = Path(os.environ.get("FOODVISION_TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


def get(url: str, headers: dict | None = None, timeout: float = 10.0, method: str = "GET"):
    """(status, headers, body) of one request; HTTP errors are returned, not raised."""
    req = urllib.request.Request(url, headers=headers or {}, method=method)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def state(base: str, headers: dict | None = None) -> dict:
    code, _, body = get(base + "state.json", headers)
    assert code == 200, body
    return json.loads(body)


def wait_for(pred, timeout: float, step: float = 0.1):
    """Poll ``pred()`` until truthy (returned) or ``timeout`` seconds pass (returns the last value)."""
    t_end = time.monotonic() + timeout
    v = pred()
    while not v and time.monotonic() < t_end:
        time.sleep(step)
        v = pred()
    return v


def page_metrics(driver) -> dict[str, str]:
    """Every element with data-metric on the page: key -> shown text."""
    return driver.execute_script(
        "var o = {}; document.querySelectorAll('[data-metric]').forEach(function (e) {"
        " o[e.getAttribute('data-metric')] = e.textContent; }); return o;")


def summary_value(summary: dict, key: str):
    if key.startswith("reject_reasons."):
        return (summary.get("reject_reasons") or {}).get(key.split(".", 1)[1])
    return summary.get(key)


def assert_shown_equals(shown: str, expected, key: str) -> None:
    """A figure shown on the page equals the summary's value (counts exactly, rates to 4 digits)."""
    if expected is None:
        assert shown == "\u2013", (key, shown)
        return
    if isinstance(expected, bool) or not isinstance(expected, (int, float)):
        assert shown == str(expected), (key, shown, expected)
        return
    if isinstance(expected, int):
        assert shown == str(expected), (key, shown, expected)
        return
    v = float(shown)
    assert abs(v - expected) <= TOL["web.shown_rel"] * max(abs(expected), 1e-12), (key, shown, expected)


def prometheus(base: str, headers: dict | None = None) -> dict[tuple[str, tuple], float]:
    """Scrape /metrics: {(sample name, sorted labels): value}."""
    from prometheus_client.parser import text_string_to_metric_families

    code, _, body = get(base + "metrics", headers)
    assert code == 200, body
    out = {}
    for fam in text_string_to_metric_families(body.decode()):
        for s in fam.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out
