"""Observers see a run's events; a failing observer never stops the line."""

import logging

import pytest

from foodvision.io.observers import LineObserver, ObserverSet


class Recorder(LineObserver):
    def __init__(self):
        self.events = []

    def run_start(self, meta):
        self.events.append(("run_start", meta))

    def decisions(self, records):
        self.events.append(("decisions", list(records)))

    def run_end(self, summary):
        self.events.append(("run_end", summary))


class Broken(LineObserver):
    calls = 0

    def status(self, state):
        Broken.calls += 1
        raise RuntimeError("observer down")


def test_events_fan_out_in_order_and_empty_blocks_are_skipped():
    a, b = Recorder(), Recorder()
    obs = ObserverSet([a, None, b])
    assert len(obs) == 2 and obs
    obs.run_start({"line": "walnut"})
    obs.decisions([])
    obs.decisions([{"id": 1}])
    obs.commands([])
    obs.run_end({"fragments": 1})
    for r in (a, b):
        assert [e for e, _ in r.events] == ["run_start", "decisions", "run_end"]
        assert r.events[1][1] == [{"id": 1}]


def test_a_failing_observer_is_logged_counted_and_dropped(caplog):
    rec = Recorder()
    obs = ObserverSet([Broken(), rec], max_errors=3)
    with caplog.at_level(logging.ERROR, logger="foodvision.io.observers"):
        for _ in range(5):
            obs.status({"state": "running"})
    assert Broken.calls == 3 and obs.errors == {"Broken": 3}
    assert len(obs) == 1
    assert any("dropped" in r.message for r in caplog.records)
    obs.run_end({})
    assert rec.events[-1] == ("run_end", {})


def test_max_errors_is_validated():
    with pytest.raises(ValueError, match="max_errors"):
        ObserverSet([], max_errors=0)
