"""The inspector's parts: detector parameters validated once, a frozen configuration, the typed tick block,
the pure product inspection, the progress protocol, detection warnings and log records."""

import dataclasses
import logging

import numpy as np
import pytest

from foodvision.xray import DetectionWarning, DetectorParams, TickBlock, detect_contaminants
from foodvision.xray.block import as_tick_block
from foodvision.xray.compensation import XLMapping
from foodvision.xray.pipeline import Inspector, InspectorConfig
from foodvision.xray.product import ProductImage, inspect_product
from foodvision.xray.range import FILLED, MEASURED
from foodvision.xray.source import IterSource, blocks_from_ticks

# ------------------------------------------------------------------ DetectorParams


@pytest.mark.parametrize("name, bad", [("false_alarm_rate", 0.0), ("false_alarm_rate", 1.0), ("false_alarm_rate", "x"),
                                       ("smooth_sigma_px", 0.0), ("smooth_sigma_px", float("nan")),
                                       ("min_size_px", -1), ("min_size_px", 2.5), ("min_size_px", True),
                                       ("hysteresis", 0.0), ("hysteresis", 1.5), ("max_detections", -3),
                                       ("n_orientations", -2), ("n_orientations", 1.5), ("n_orientations", True),
                                       ("along_px", 0.0), ("across_px", -1.0), ("across_px", float("inf"))])
def test_detector_params_name_the_bad_parameter(name, bad):
    with pytest.raises((ValueError, TypeError), match=name):
        DetectorParams(**{name: bad})


def test_detector_params_are_frozen_and_normalised():
    p = DetectorParams(n_orientations=6.0, min_size_px=np.int64(4), false_alarm_rate=np.float32(0.25))
    assert p.n_orientations == 6 and type(p.n_orientations) is int and type(p.min_size_px) is int
    assert type(p.false_alarm_rate) is float
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.false_alarm_rate = 0.5
    assert DetectorParams(**p.to_dict()) == p
    assert hash(p) == hash(DetectorParams(**p.to_dict()))


# ------------------------------------------------------------------ InspectorConfig


def test_inspector_config_is_frozen_and_holds_its_detector_params():
    cfg = InspectorConfig(false_alarm_rate=0.02, n_orientations=4, save_crops="all")
    assert cfg.detector == DetectorParams(false_alarm_rate=0.02, n_orientations=4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.false_alarm_rate = 0.1
    cfg2 = dataclasses.replace(cfg, hysteresis=0.5)
    assert cfg2.detector.hysteresis == 0.5 and cfg2.detector.n_orientations == 4 and cfg2.save_crops == "all"
    assert cfg.detector.hysteresis == 0.6  # the original is untouched
    p = DetectorParams(min_size_px=5, max_detections=7)
    assert InspectorConfig(**p.to_dict()).detector == p
    assert dataclasses.replace(cfg, **p.to_dict()).detector == p
    with pytest.raises(ValueError, match="detector"):
        dataclasses.replace(cfg, detector=p)  # derived from the fields, not an argument
    with pytest.raises(ValueError, match="false_alarm_rate"):
        dataclasses.replace(cfg, false_alarm_rate=2.0)
    with pytest.raises(ValueError, match="save_crops"):
        InspectorConfig(save_crops="some")


# ------------------------------------------------------------------ detect_contaminants(params)


def _blob_image(seed=0, shape=(48, 60)):
    rng = np.random.default_rng(seed)
    r = rng.normal(0.0, 1.0, shape)
    r[20:23, 30:33] += 6.0
    r[35:37, 10:13] += 4.0
    return r, np.ones(shape), np.ones(shape, bool)


def test_detect_contaminants_takes_params_or_the_same_keywords():
    r, s, v = _blob_image()
    p = DetectorParams(false_alarm_rate=0.05, min_size_px=2, hysteresis=0.7, n_orientations=3)
    d1, i1 = detect_contaminants(r, s, v, p, tick0=100, u0=7)
    d2, i2 = detect_contaminants(r, s, v, false_alarm_rate=0.05, min_size_px=2, hysteresis=0.7, n_orientations=3,
                                 tick0=100, u0=7)
    d3, i3 = detect_contaminants(r, s, v, DetectorParams(false_alarm_rate=0.05), min_size_px=2, hysteresis=0.7,
                                 n_orientations=3, tick0=100, u0=7)
    assert d1 and [d.to_dict() for d in d1] == [d.to_dict() for d in d2] == [d.to_dict() for d in d3]
    assert i1 == i2 == i3
    one, _ = detect_contaminants(r, s, v, dataclasses.replace(p, max_detections=1))
    assert len(one) == 1 and one[0].score == max(d.score for d in d1)


def test_detect_contaminants_rejects_unknown_keywords_and_foreign_params():
    r, s, v = _blob_image()
    with pytest.raises(TypeError, match="false_alarm"):
        detect_contaminants(r, s, v, false_alarm=0.1)
    with pytest.raises(TypeError, match="DetectorParams"):
        detect_contaminants(r, s, v, {"false_alarm_rate": 0.1})
    with pytest.raises(ValueError, match="false_alarm_rate"):
        detect_contaminants(r, s, v, false_alarm_rate=1.5)


# ------------------------------------------------------------------ TickBlock


def test_tick_block_fields_and_dict_access():
    xr = np.zeros((4, 8), np.uint16)
    b = TickBlock(10, 14, xray=xr, profiles={"A1": (np.zeros((4, 3)), np.zeros((4, 3)))})
    assert b.n_ticks == 4 and b["xray"] is xr and b.get("windows") is None and b.get("dark", 1) == 1
    with pytest.raises(KeyError):
        b["dark"]
    with pytest.raises(ValueError, match="k1 >= k0"):
        TickBlock(5, 4)
    with pytest.raises(TypeError, match="integer"):
        TickBlock("a", 4)
    c = as_tick_block({"k0": 0, "k1": 2, "xray": xr[:2], "extra": 1})
    assert isinstance(c, TickBlock) and c.k1 == 2 and c.profiles is None
    assert as_tick_block(c) is c
    with pytest.raises(KeyError, match="k1"):
        as_tick_block({"k0": 0})
    with pytest.raises(TypeError, match="TickBlock"):
        as_tick_block([0, 1])


def test_sources_yield_tick_blocks(small_pass):
    lay, blocks = small_pass
    src = IterSource(iter(blocks[:3]), lay.n_ticks)
    out = list(src.blocks())
    assert out and all(isinstance(b, TickBlock) for b in out)
    assert [(b.k0, b.k1) for b in out] == [(b["k0"], b["k1"]) for b in blocks[1:3]]


def test_blocks_from_ticks_cut_at_gaps():
    from foodvision.io.recording import TickData

    n = 6
    ticks = [TickData(t, np.full(n, t, np.uint16), {"A1": None}, []) for t in (0, 1, 2, 5, 6)]
    out = list(blocks_from_ticks(ticks, n, block=2))
    assert [(b.k0, b.k1) for b in out] == [(0, 2), (2, 3), (5, 7)]
    assert all(isinstance(b, TickBlock) and b.frames == {"A1": [None] * b.n_ticks} for b in out)


# ------------------------------------------------------------------ inspect_product


def _slab(index=0, blob=True, bad_line=None, seed=3):
    """A 40 x 50 px product of smooth thickness, attenuation = f(D) + photon-like noise (+ a 3 x 3 px blob)."""
    rng = np.random.default_rng(seed)
    T, U = 40, 50
    t, u = np.mgrid[0:T, 0:U]
    D = 12.0 + 8.0 * np.sin(np.pi * u / U) * np.sin(np.pi * (t + 1) / (T + 1))
    D[:, :4] = D[:, -4:] = 0.0  # belt at the sides
    A = 0.038 * D - 1e-4 * D ** 2 + rng.normal(0.0, 0.004, D.shape)
    if blob:
        A[18:21, 24:27] += 0.08
    F = np.full(D.shape, MEASURED, np.uint8)
    F[5, 10:14] = FILLED
    bad = np.zeros(T, bool)
    if bad_line is not None:
        bad[bad_line] = True
        A[bad_line] = np.nan
    m = XLMapping().fit(D[D > 0][:, None], (0.038 * D - 1e-4 * D ** 2)[D > 0])
    im = ProductImage(index=index, ticks=np.arange(500, 500 + T), u0=300, attenuation=A, range_mm=D, flags=F,
                      bad=bad)
    return im, m


def test_inspect_product_is_pure_and_finds_the_blob(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    im, m = _slab()
    before = {k: np.array(getattr(im, k), copy=True) for k in ("attenuation", "range_mm", "flags", "bad", "ticks")}
    cfg = InspectorConfig()
    a = inspect_product(im, m, 0.0, cfg, pitch_mm=0.4, pixel_mm=0.37, return_field=True)
    b = inspect_product(im, m, 0.0, cfg, pitch_mm=0.4, pixel_mm=0.37, return_field=True)
    assert a.result.to_dict() == b.result.to_dict() and np.array_equal(a.z, b.z)
    for k, v in before.items():  # the inputs are not modified
        assert np.array_equal(getattr(im, k), v, equal_nan=True)
    assert list(tmp_path.iterdir()) == []  # no files
    res = a.result
    assert res.decision == "reject" and res.ticks == [500, 539] and res.u_range == [300, 349] and res.crop is None
    d = res.detections[0]
    assert 517 <= d.tick <= 521 and 323 <= d.u <= 327
    assert a.z.shape == im.attenuation.shape and a.z.dtype == np.float32 and a.threshold == res.threshold
    arrays = a.crop_arrays()
    assert set(arrays) == {"A", "D", "residual", "baseline", "flag", "tick0", "u0", "z", "threshold"}
    assert arrays["tick0"] == 500 and arrays["u0"] == 300
    clean = inspect_product(_slab(blob=False)[0], m, 0.0, cfg, pitch_mm=0.4, pixel_mm=0.37).result
    assert clean.decision == "accept" and clean.reasons == [] and clean.detections == []


def test_inspect_product_rejects_fail_safe():
    im, m = _slab(blob=False, bad_line=12)
    res = inspect_product(im, m, 0.0, InspectorConfig(), pitch_mm=0.4, pixel_mm=0.37).result
    assert res.decision == "reject" and res.bad_ticks == 1 and res.reasons == ["incomplete: bad line(s) in the product"]
    res = inspect_product(_slab(blob=False)[0], None, None, InspectorConfig(), pitch_mm=0.4, pixel_mm=0.37).result
    assert res.decision == "reject" and "no f_XL yet" in res.reasons and np.isnan(res.threshold)


# ------------------------------------------------------------------ Inspector: progress, warnings, logging


def test_inspector_run_reports_progress_done_total(small_pass, mapper, rig):
    from threadpoolctl import threadpool_limits

    lay, blocks = small_pass
    src = IterSource(iter(blocks), lay.n_ticks)
    insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900)
    calls = []
    with threadpool_limits(1):
        res = list(insp.run(src, progress=lambda done, total: calls.append((done, total))))
    assert len(res) == 3
    assert calls and all(total == lay.n_ticks for _, total in calls)
    done = [d for d, _ in calls]
    assert done == sorted(done) and done[-1] == lay.n_ticks


def test_unfinished_inspection_warns_and_state_changes_are_logged(mapper, caplog):
    n = mapper.n_pixels
    dark, bright = np.full(n, 100.0), np.full(n, 4000.0)
    lines = np.full((60, n), 4000, np.uint16)
    lines[15:45, 300:700] = 1500  # a product the range does not see: no f_XL can be fitted
    insp = Inspector(mapper, dark, bright)
    with caplog.at_level(logging.DEBUG, logger="foodvision.xray"):
        with pytest.warns(DetectionWarning, match=r"product 0 \(ticks .*\) rejected without a full inspection"):
            res = insp.feed(TickBlock(0, 60, xray=lines, profiles={})) + insp.finish()
    assert [r.decision for r in res] == ["reject"]
    assert any(r.name == "foodvision.xray.pipeline" and "product 0" in r.getMessage() for r in caplog.records)
