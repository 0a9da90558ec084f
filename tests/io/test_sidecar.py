"""Line observers in a child process, for real: a real child, real pipes, real crashes, /proc to check."""

import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from procs import children as _children  # noqa: E402
from procs import running as _running  # noqa: E402
from procs import wait_gone as _wait_gone  # noqa: E402
from sidecar_observers import Broken, Collector  # noqa: E402

from foodvision.io.observers import ObserverSet  # noqa: E402
from foodvision.io.sidecar import ProcessObserver, SidecarError  # noqa: E402


def test_events_arrive_in_order_in_a_child_process_and_close_returns_its_result():
    before = set(_children())
    obs = ProcessObserver(Collector, name="collector")
    assert obs.pid != os.getpid() and obs.info == {"pid": obs.pid} and obs.pid in _children()
    assert obs.events == {"run_start", "decisions", "reject_image", "status", "run_end"}
    line = ObserverSet([obs])
    line.run_start({"line": "walnut", "run_id": "r1"})
    sent = []
    for i in range(300):
        t0 = time.perf_counter()
        img = np.full((40, 30), i % 256, np.uint8)
        line.decisions([{"i": i}])
        line.reject_image({"id": i, "image": img})
        line.status({"block": i})
        sent.append(t0)
    line.commands(["not handled by the child: not sent"])
    line.run_end({"fragments": 300})
    assert obs.call("count") == 1 + 3 * 300 + 1            # after every event sent before it
    res = obs.close()
    assert res["pid"] == obs.pid and obs.exitcode == 0 and not _running(obs.pid)
    kinds = [k for k, _, _ in res["got"]]
    assert kinds[0] == "run_start" and kinds[-1] == "run_end" and "commands" not in kinds
    assert [v[0]["i"] for k, v, _ in res["got"] if k == "decisions"] == list(range(300))
    imgs = [v for k, v, _ in res["got"] if k == "reject_image"]
    assert [e["id"] for e in imgs] == list(range(300))
    assert all(e["image"].dtype == np.uint8 and e["image"].shape == (40, 30) and e["image"][0, 0] == e["id"] % 256
               for e in imgs)
    # event_time() in the child is the line's clock when the event was sent
    times = [t for k, _, t in res["got"] if k == "decisions"]
    assert all(a <= b for a, b in zip(sent, times)) and times == sorted(times)
    assert obs.dropped == 0 and obs.lost == 0 and obs.sent == 1 + 3 * 300 + 1 + 2   # + the call, the close
    assert obs.close() is res                                 # closing twice: the same result
    assert set(_children()) <= before


def test_an_observer_that_cannot_be_built_raises_its_error_in_the_parent():
    with pytest.raises(ValueError, match="port 1 is taken"):
        ProcessObserver(Broken)
    with pytest.raises(TypeError, match="picklable"):
        ProcessObserver(Collector, kwargs={"fail_on": lambda: 0})
    assert not [p for p in _children() if _running(p)]


def test_an_observer_error_in_the_child_is_reported_and_logged_and_the_events_go_on(caplog):
    caplog.set_level(logging.WARNING)
    obs = ProcessObserver(Collector, kwargs={"fail_on": "status"}, name="failing", max_errors=3)
    obs.run_start({})
    for i in range(5):
        obs.status({"i": i})
        obs.decisions([i])
    obs.run_end({})
    res = obs.close()
    assert obs.errors == 3 and obs.exitcode == 0
    # after max_errors the child stops calling its observer
    assert [k for k, _, _ in res["got"]] == ["run_start", "decisions", "decisions"]
    msgs = [r.getMessage() for r in caplog.records]
    assert sum("failing process: its observer failed on status" in m and "cannot take status" in m
               for m in msgs) == 3
    assert any("observer dropped after 3 failures" in m for m in msgs)


def test_a_child_that_dies_is_reported_and_the_line_goes_on(caplog):
    caplog.set_level(logging.ERROR, logger="foodvision.io.sidecar")
    obs = ProcessObserver(Collector, kwargs={"crash_on": "decisions"}, name="crashing", flush_interval_s=0)
    obs.run_start({})
    obs.decisions([1])                        # the child exits with code 3 on this one
    assert _wait_gone(obs.pid, 10)
    for i in range(50):                       # the first write after the crash notices it
        obs.decisions([i])
    obs.run_end({})
    assert obs.close() is None and obs.exitcode == 3 and obs.lost >= 50
    assert any("crashing process died (exit code 3)" in r.getMessage() for r in caplog.records)
    assert not _running(obs.pid)
    with pytest.raises(SidecarError):
        obs.call("count")


def test_a_lossy_observer_drops_pictures_when_the_child_falls_behind_but_keeps_the_rest():
    big = np.zeros((600, 600), np.uint8)      # 360 kB: the 1 MiB pipe holds about three
    obs = ProcessObserver(Collector, kwargs={"slow_s": 0.02}, lossy=True)
    obs.run_start({})
    for i in range(40):
        obs.reject_image({"id": i, "image": big})
        obs.decisions([i])
        obs.status({"i": i})
    obs.run_end({"n": 40})
    res = obs.close()
    got = res["got"]
    assert obs.dropped > 0 and obs.lost == 0
    assert len([k for k, _, _ in got if k == "reject_image"]) == 40 - obs.dropped
    assert [v[0] for k, v, _ in got if k == "decisions"] == list(range(40))
    st = [v["i"] for k, v, _ in got if k == "status"]
    assert st == sorted(st) and st[-1] == 39                 # the newest status always arrives
    assert got[-1][0] == "run_end"


def test_a_lossless_observer_keeps_every_event_in_order_when_the_child_falls_behind():
    big = np.zeros((600, 600), np.uint8)
    obs = ProcessObserver(Collector, kwargs={"slow_s": 0.01}, lossy=False)
    obs.run_start({})
    for i in range(30):
        obs.reject_image({"id": i, "image": big})
        obs.status({"i": i})
    waiting = len(obs._pending)                  # the line went on while frames waited for room in the pipe
    res = obs.close()
    assert obs.dropped == 0 and obs.backlog_max > 1           # frames waited in the parent: none was lost
    assert [v["id"] for k, v, _ in res["got"] if k == "reject_image"] == list(range(30))
    assert [v["i"] for k, v, _ in res["got"] if k == "status"] == list(range(30))
    assert waiting > 0


_ORPHAN = r"""
import sys
sys.path.insert(0, sys.argv[1])
from sidecar_observers import Collector
from foodvision.io.sidecar import ProcessObserver
obs = ProcessObserver(Collector)
print(obs.pid, flush=True)
import time
time.sleep(60)
"""


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_the_child_ends_when_its_parent_dies(sig):
    parent = subprocess.Popen([sys.executable, "-c", _ORPHAN, str(Path(__file__).parent)], stdout=subprocess.PIPE,
                              text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        child = int(parent.stdout.readline())
        assert _running(child)
        parent.send_signal(sig)
        parent.wait(10)
        assert _wait_gone(child, 15), "the child outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
