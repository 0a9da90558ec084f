"""A real two-process Dask cluster on 127.0.0.1, shared by the cluster tests."""

import pytest

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def client():
    from foodvision.cluster import open_client

    with open_client(n_workers=2, memory_limit=None) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """Two small recorded fillet passes of the default rig and its calibration file."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.rig import default_rig
    from foodvision.sim.twin import RigTwin

    rig = default_rig()
    root = tmp_path_factory.mktemp("archive")
    recs = []
    for k, seed in enumerate((3, 4)):
        twin = RigTwin(rig, seed=seed)
        rec = root / f"shift-{k}"
        w = RecordingWriter(rec, rig.public(), None)
        with threadpool_limits(1):
            simulate_fillets(w, twin, 2, np.random.default_rng(seed + 10))
        w.write_json("truth.json", twin.truth())
        w.close()
        recs.append(rec)
    return recs, recs[0] / "truth.json"
