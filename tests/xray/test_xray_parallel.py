"""The inspector's worker threads, the optional baseline and the compiled X-ray-only background
give the same products as the serial, reference code paths."""

import warnings

import numpy as np
import pytest
from scipy import ndimage as ndi
from threadpoolctl import threadpool_limits

from foodvision.io.atomic import atomic_write_npz
from foodvision.io.audit import AuditLog, data_records
from foodvision.xray.detection import DetectionWarning
from foodvision.xray.noise import xray_background
from foodvision.xray.pipeline import Inspector, InspectorConfig
from foodvision.xray.source import IterSource


def _products(mapper, lay, blocks, rig, tmp_path, name, workers, **cfg):
    src = IterSource(iter(blocks), lay.n_ticks)
    folder = tmp_path / name
    folder.mkdir()
    with AuditLog(folder / "audit.jsonl", fsync=False) as log, threadpool_limits(1):
        insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900,
                         config=InspectorConfig(save_crops="all", **cfg), audit=log, crops_dir=folder / "crops",
                         workers=workers)
        res = [r.to_dict() for r in insp.run(src)]
    audit = data_records(folder / "audit.jsonl")   # each run's run-start marker (pid, time, key) differs
    return insp, res, audit, folder / "crops"


def _reference_background(A, mask, size):
    a = np.where(mask, A, 0.0)
    return ndi.median_filter(ndi.median_filter(a, size=(1, size), mode="nearest"), size=(size, 1), mode="nearest")


@pytest.mark.parametrize(("shape", "size"), [((60, 80), 15), ((7, 3), 15), ((1, 1), 15), ((30, 41), 4),
                                             ((30, 40), 1), ((20, 20), 2), ((16, 5), 16)])
def test_xray_background_equals_scipy_median_filter(shape, size):
    rng = np.random.default_rng(size + shape[0])
    # rounded values: many ties, the case where a running median's bookkeeping goes wrong
    A = np.round(rng.standard_normal(shape), 1)
    mask = rng.random(shape) > 0.3
    np.testing.assert_array_equal(xray_background(A, mask, size), _reference_background(A, mask, size))


def test_xray_background_non_finite_input_is_scipy():
    A = np.ones((10, 12))
    A[3, 4] = np.nan
    mask = np.ones_like(A, bool)
    np.testing.assert_array_equal(xray_background(A, mask, 5), _reference_background(A, mask, 5))


def test_workers_give_identical_products_audit_and_crops(small_pass, mapper, rig, tmp_path):
    lay, blocks = small_pass
    _, serial, audit0, crops0 = _products(mapper, lay, blocks, rig, tmp_path, "serial", 0)
    insp, threaded, audit2, crops2 = _products(mapper, lay, blocks, rig, tmp_path, "threaded", 2)
    assert [r["decision"] for r in serial] == ["accept", "reject", "accept"]
    assert threaded == serial
    # the hash chain included: same records, same order
    assert audit2 == audit0 and len(audit0) == 1
    for r in serial:
        a, b = np.load(crops0 / r["crop"]), np.load(crops2 / r["crop"])
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])
    assert insp.cpu_seconds["workers"] > 0 and insp.cpu_seconds["calling_thread"] > 0
    assert insp._pool is None and not insp._pending  # finish() drained and stopped the threads


def test_without_baseline_the_decisions_are_unchanged(small_pass, mapper, rig, tmp_path):
    lay, blocks = small_pass
    _, full, _, _ = _products(mapper, lay, blocks, rig, tmp_path, "full", 1)
    _, nob, _, crops = _products(mapper, lay, blocks, rig, tmp_path, "nobaseline", 1, baseline=False)
    assert all(r["baseline_decision"] is None and r["baseline_detections"] == [] for r in nob)
    drop = ("baseline_decision", "baseline_detections")
    assert [{k: v for k, v in r.items() if k not in drop} for r in nob] == \
           [{k: v for k, v in r.items() if k not in drop} for r in full]
    assert not np.load(crops / nob[0]["crop"])["baseline"].any()


def test_worker_results_keep_the_warnings_of_incomplete_products(mapper, rig):
    # a product inspected before any f_XL: rejected, with a DetectionWarning raised in the calling thread
    rng = np.random.default_rng(0)
    n = mapper.n_pixels
    insp = Inspector(mapper, np.zeros(n), np.full(n, 4000.0), workers=1,
                     config=InspectorConfig(object_attenuation=0.03))
    xr = np.full((40, n), 4000, np.uint16)
    xr[5:30, 100:200] = 2000 + rng.integers(0, 5, (25, 100))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = insp.feed({"k0": 0, "k1": 40, "xray": xr}) + insp.finish()
    assert [r.decision for r in res] == ["reject"]
    assert any(issubclass(w.category, DetectionWarning) for w in caught)


def test_inspector_and_config_reject_bad_new_options(mapper):
    n = mapper.n_pixels
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="workers must be an int >= 0"):
            Inspector(mapper, np.zeros(n), np.ones(n), workers=bad)
    with pytest.raises(ValueError, match="baseline must be True or False"):
        InspectorConfig(baseline=1)
    for bad in (-1, 10, 1.0, True):
        with pytest.raises(ValueError, match="crop_compresslevel must be an int in 0..9"):
            InspectorConfig(crop_compresslevel=bad)


@pytest.mark.parametrize("level", [None, 0, 1, 9])
def test_atomic_write_npz_levels_round_trip(tmp_path, level):
    rng = np.random.default_rng(1)
    arrays = {"A": rng.standard_normal((30, 20)).astype(np.float32), "flag": rng.integers(0, 3, (30, 20), np.uint8),
              "tick0": 17, "threshold": float("nan")}
    p = atomic_write_npz(tmp_path / "c.npz", arrays, compresslevel=level)
    back = np.load(p)
    assert sorted(back.files) == sorted(arrays)
    for k, v in arrays.items():
        np.testing.assert_array_equal(back[k], np.asarray(v))
    with pytest.raises(FileExistsError):
        atomic_write_npz(p, arrays, compresslevel=level)
    with pytest.raises(ValueError, match="compresslevel must be an int in 0..9"):
        atomic_write_npz(tmp_path / "d.npz", arrays, compresslevel=12)


def test_prefetched_blocks_keep_order_raise_errors_and_stop_early():
    from foodvision.xray.pipeline import _prefetched

    assert list(_prefetched(iter(range(50)), 2, {})) == list(range(50))

    def failing():
        yield 1
        raise OSError("truncated recording")

    g = _prefetched(failing(), 2, {})
    assert next(g) == 1
    with pytest.raises(OSError, match="truncated recording"):
        next(g)
    cpu = {}
    g = _prefetched(iter(range(10_000)), 2, cpu)
    assert next(g) == 0
    g.close()  # the consumer stops: the reading thread ends too
    assert cpu["reader"] >= 0.0
