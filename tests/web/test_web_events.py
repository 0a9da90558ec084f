"""The reject pictures the lines hand to their observers (the events the live page needs)."""

import numpy as np

from foodvision.io.observers import LineObserver, ObserverSet


class _Collect(LineObserver):
    def __init__(self):
        self.images, self.records, self.meta = [], [], None

    def run_start(self, meta):
        self.meta = meta

    def decisions(self, records):
        self.records += list(records)

    def reject_image(self, event):
        self.images.append(event)


def test_every_walnut_reject_comes_with_its_crop(model):
    from foodvision.sorter.simulate import simulate_sort

    c = _Collect()
    s = simulate_sort(1.0, 3, model, observers=[c])
    rejects = {d.fragment_id: d for d in c.records if d.decision == "reject"}
    assert len(c.images) == len(rejects) == s["rejected"] > 0
    for ev in c.images:
        d = rejects[ev["id"]]
        img = ev["image"]
        assert img.dtype == np.uint8 and img.shape == (d.tick1 - d.tick0 + 1, d.col1 - d.col0 + 1)
        assert ev["reason"] == d.reason and ev["score"] == d.score
        assert (ev["nozzles"] is None) == (d.command is None)
        assert img.mean() < 225          # the backlit fragment is darker than the empty belt


def test_the_poultry_run_names_its_crops_folder(fillet_recording, tmp_path):
    from threadpoolctl import threadpool_limits

    from foodvision.xray.run import inspect_recording

    rec, rig = fillet_recording
    c = _Collect()
    with threadpool_limits(1):
        inspect_recording(rec, rig, tmp_path / "o", report=False, observers=[c])
    assert c.meta["crops_dir"] == str(tmp_path / "o" / "crops")
    assert c.records and all((tmp_path / "o" / "crops" / p["crop"]).is_file() for p in c.records)


def test_an_observer_without_an_optional_event_is_not_told():
    class Old:                            # an observer written before reject_image existed
        def __init__(self):
            self.n = 0

        def status(self, state):
            self.n += 1

    o = Old()
    obs = ObserverSet([o])
    obs.reject_image({"id": 1})
    obs.status({})
    assert o.n == 1 and obs.errors == {}
