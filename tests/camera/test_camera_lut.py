"""CCD -> X-ray look-up tables."""

import numpy as np
import pytest
from tolerances import TOL

from foodvision.camera import build_ccd_xray_luts
from foodvision.camera._demo import demo_ccd, demo_xray
from foodvision.camera.lut import build_ccd_xray_luts_numpy


@pytest.fixture(scope="module")
def rig():
    return demo_ccd(), demo_xray()


@pytest.fixture(scope="module")
def luts(rig):
    return build_ccd_xray_luts(*rig, image_shape=(480, 640), height_range_mm=(0.0, 60.0))


def test_shapes_dtypes_and_nan_region(luts):
    for name in ("position", "path", "height", "x_w"):
        a = getattr(luts, name)
        assert a.shape == (480, 640) and a.dtype == np.float32
        assert np.array_equal(np.isnan(a), ~luts.valid)
    assert 0.05 < luts.valid.mean() < 0.95  # the demo CCD sees both the belt region and beyond it
    h = luts.height[luts.valid]
    assert h.min() >= 0.0 and h.max() <= 60.0


def test_kernel_matches_class_methods(rig):
    for kwargs in ({}, {"x_range_mm": (-40.3, 50.3), "height_range_mm": (5.3, 29.7)}):
        a = build_ccd_xray_luts(*rig, image_shape=(480, 640), **kwargs)
        b = build_ccd_xray_luts_numpy(*rig, image_shape=(480, 640), **kwargs)
        assert a.valid.sum() > 1000
        for name in ("position", "path", "height", "x_w"):
            x, y = getattr(a, name), getattr(b, name)
            assert np.array_equal(np.isnan(x), np.isnan(y))
            assert np.nanmax(np.abs(x - y)) <= TOL["lut_kernel_px"]


def test_tables_agree_with_the_cameras(rig, luts):
    ccd, xr = rig
    rows, cols = np.nonzero(luts.valid)
    idx = np.random.default_rng(0).choice(len(rows), 500, replace=False)
    px = np.column_stack([cols[idx], rows[idx]]).astype(float)
    xy = ccd.unproject_to_plane(px)
    assert np.allclose(luts.position[rows[idx], cols[idx]], xr.project(xy), atol=TOL["lut_kernel_px"])
    assert np.allclose(luts.path[rows[idx], cols[idx]], xr.path_length(xy), atol=TOL["lut_kernel_px"])
    assert np.allclose(luts.height[rows[idx], cols[idx]], -xy[:, 1], atol=TOL["lut_kernel_px"])


def test_nan_outside_belt_region(rig, luts):
    ccd, _ = rig
    rows, cols = np.nonzero(~luts.valid)
    px = np.column_stack([cols, rows]).astype(float)
    xy = ccd.unproject_to_plane(px)
    h = -xy[:, 1]
    assert np.all(~np.isfinite(h) | (h < 0.0) | (h > 60.0))


def test_nan_outside_x_range(rig):
    ccd, _ = rig
    lut = build_ccd_xray_luts(*rig, image_shape=(480, 640), height_range_mm=(0.0, 60.0), x_range_mm=(-20.0, 30.0))
    assert lut.valid.sum() > 1000
    assert np.nanmin(lut.x_w) >= -20.0 and np.nanmax(lut.x_w) <= 30.0
    rows, cols = np.nonzero(~lut.valid)
    xy = ccd.unproject_to_plane(np.column_stack([cols, rows]).astype(float))
    h = -xy[:, 1]
    inside = np.isfinite(h) & (h >= 0.0) & (h <= 60.0) & (xy[:, 0] >= -20.0) & (xy[:, 0] <= 30.0)
    # a NaN pixel sees a point outside the region (up to round-off at the region's boundary)
    gap = np.min(np.abs(np.column_stack([xy[:, 0] + 20.0, xy[:, 0] - 30.0, h, h - 60.0])), axis=1)
    assert not np.any(inside & (gap > TOL["lut_region_edge_mm"]))


def test_bilinear_lookup(rig, luts):
    ccd, xr = rig
    rng = np.random.default_rng(1)
    rows, cols = np.nonzero(luts.valid)
    pick = rng.choice(len(rows), 400, replace=False)
    c = cols[pick] + rng.uniform(-0.5, 0.5, 400)
    r = rows[pick] + rng.uniform(-0.5, 0.5, 400)
    v = luts.lookup(c, r)
    ok = np.isfinite(v["position"])
    assert ok.mean() > 0.9
    xy = ccd.unproject_to_plane(np.column_stack([c, r])[ok])
    assert np.abs(v["position"][ok] - xr.project(xy)).max() < TOL["lut_bilinear_px"]
    assert np.abs(v["path"][ok] - xr.path_length(xy)).max() < TOL["lut_bilinear_mm"]
    assert np.abs(v["height"][ok] + xy[:, 1]).max() < TOL["lut_bilinear_mm"]
    # at integer positions the lookup returns the table entries exactly
    w = luts.lookup(cols[pick].astype(float), rows[pick].astype(float))
    assert np.array_equal(w["position"], luts.position[rows[pick], cols[pick]].astype(np.float64))
    # outside the image: NaN
    out = luts.lookup(np.array([-1.0, 700.0, 10.0]), np.array([10.0, 10.0, 480.5]))
    assert np.isnan(out["position"]).all()


def test_bad_inputs(rig):
    ccd, xr = rig
    with pytest.raises(TypeError, match="ccd must be a TsaiCamera"):
        build_ccd_xray_luts(xr, xr)
    with pytest.raises(TypeError, match="xray must be a LineScanCamera"):
        build_ccd_xray_luts(ccd, ccd)
    with pytest.raises(ValueError, match="height_range_mm must be"):
        build_ccd_xray_luts(ccd, xr, height_range_mm=(60, 0))
    with pytest.raises(ValueError, match="image_shape must be positive"):
        build_ccd_xray_luts(ccd, xr, image_shape=(0, 640))
    luts = build_ccd_xray_luts(ccd, xr, image_shape=(10, 10))
    with pytest.raises(ValueError, match="cols and rows must have the same length"):
        luts.lookup([1.0, 2.0], [1.0])
