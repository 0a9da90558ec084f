"""The lossy channel and the binding rule, without a server."""

import threading

import pytest

from foodvision.web.channel import LossyChannel
from foodvision.web.server import check_bind, parse_bind


def test_the_channel_drops_the_oldest_events_and_counts_them():
    ch = LossyChannel(4)
    for i in range(10):
        ch.put(i)
    assert ch.drain() == [6, 7, 8, 9]
    assert (ch.offered, ch.dropped) == (10, 6)
    assert ch.drain() == []


def test_latest_values_replace_each_other():
    ch = LossyChannel(2)
    assert ch.latest("status") is None
    ch.set("status", {"n": 1})
    ch.set("status", {"n": 2})
    assert ch.latest("status") == {"n": 2}


def test_the_writer_never_waits_for_a_reader_that_never_reads():
    ch = LossyChannel(8)
    done = threading.Event()

    def write():
        for i in range(100_000):
            ch.put(i)
        done.set()

    t = threading.Thread(target=write)
    t.start()
    t.join(60)
    assert done.is_set() and len(ch) == 8 and ch.dropped == 100_000 - 8


@pytest.mark.parametrize("bad", [0, -1, 2.5, None])
def test_the_channel_size_is_validated(bad):
    with pytest.raises(ValueError, match="maxlen"):
        LossyChannel(bad)


@pytest.mark.parametrize("text, host, port", [("127.0.0.1:8080", "127.0.0.1", 8080), ("8080", "127.0.0.1", 8080),
                                              ("[::1]:0", "::1", 0), ("0.0.0.0:9", "0.0.0.0", 9)])
def test_parse_bind(text, host, port):
    assert parse_bind(text) == (host, port)


@pytest.mark.parametrize("bad", ["", "host", "127.0.0.1:", "127.0.0.1:http", "1.2.3.4:70000"])
def test_parse_bind_names_the_option(bad):
    with pytest.raises(ValueError, match="--serve expects HOST:PORT"):
        parse_bind(bad)


def test_the_binding_rule():
    for local in ("127.0.0.1", "::1", "localhost"):
        assert check_bind(local) is False
    for other in ("0.0.0.0", "127.0.0.2", "192.168.1.5", "::"):
        with pytest.raises(ValueError, match="--serve-public"):
            check_bind(other)
        with pytest.raises(ValueError, match="access token"):
            check_bind(other, public=True)
        assert check_bind(other, public=True, token="t0k3n") is True


def test_without_the_web_extra_the_error_names_it(monkeypatch):
    import sys

    from foodvision.web.server import LiveServer

    monkeypatch.setitem(sys.modules, "uvicorn", None)      # as if not installed
    with pytest.raises(ImportError, match=r"foodvision\[web\]"):
        LiveServer()


def test_the_observer_keeps_the_lines_figures_in_the_channel():
    from foodvision.web.observer import LATENCY_BOUNDS_MS, WebObserver

    class D:
        def __init__(self, ms):
            self.latency_ms = ms

    ch = LossyChannel(4)
    obs = WebObserver(ch, run_id="r1")
    obs.run_start({"line": "walnut"})
    assert ch.latest("run_start")[1]["run_id"] == "r1"
    obs.decisions([D(0.1), D(3.0), D(float("nan")), D(5000.0)])
    obs.status({"fragments": 4, "state": "running"})
    st = ch.latest("status")
    assert st["fragments"] == 4 and sum(st["latency_counts"]) == 3
    assert st["latency_counts"][0] == 1 and st["latency_counts"][len(LATENCY_BOUNDS_MS)] == 1
    for i in range(10):
        obs.reject_image({"id": i})
    assert [e[1]["id"] for e in ch.drain()] == [6, 7, 8, 9] and ch.dropped == 6
    obs.run_end({"fragments": 4})
    assert ch.latest("summary") == {"fragments": 4}
