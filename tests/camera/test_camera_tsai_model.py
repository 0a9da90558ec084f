"""Tsai camera model: round trips, analytic Jacobians, serialisation, validation."""

import numpy as np
import pytest
from camera_scenes import PULNIX, random_ccd, visible_grid
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.camera import SensorConstants, TsaiCamera
from foodvision.camera import _kernels as K

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def _fd(fun, x, h):
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h[i] if np.ndim(h) else h
        cols.append((fun(x + e) - fun(x - e)) / (2 * e[i]))
    return np.stack(cols, axis=-1)


@settings(max_examples=25, deadline=None)
@given(seed=seeds)
def test_project_unproject_roundtrip(seed):
    rng = np.random.default_rng(seed)
    cam = random_ccd(rng)
    P = visible_grid(cam, pitch=25.0)
    px = cam.project(P)
    back = cam.unproject_to_plane(px)
    assert np.abs(back - P[:, :2]).max() < TOL["roundtrip_mm"] * 1e3  # mm scale ~1e2-1e3
    again = cam.project(np.column_stack([back, np.zeros(len(back))]))
    assert np.abs(again - px).max() < TOL["roundtrip_px"]


@settings(max_examples=25, deadline=None)
@given(seed=seeds, k=st.floats(min_value=-3e-3, max_value=3e-3))
def test_distort_undistort_roundtrip(seed, k):
    rng = np.random.default_rng(seed)
    cam = random_ccd(rng)
    cam = TsaiCamera(cam.sensor, cam.f, k, cam.R, cam.T, cam.cx, cam.cy)
    px = np.column_stack([rng.uniform(0, 639, 50), rng.uniform(0, 479, 50)])
    u = cam.undistort_pixels(px)
    assert np.abs(cam.distort_pixels(u) - px).max() < TOL["roundtrip_px"]
    xy = rng.uniform(-2.5, 2.5, (50, 2))
    assert np.abs(cam.undistort(cam.distort(xy)) - xy).max() < TOL["roundtrip_mm"]


def test_distort_beyond_fold_is_nan():
    k = -0.05  # fold radius 1/sqrt(0.15) = 2.58 mm maps to ru = 1.72 mm
    xd, yd = K.distort_sensor(np.array([1.0, 1.8, 3.0]), np.zeros(3), k)
    assert np.isfinite(xd[0]) and np.isnan(xd[1]) and np.isnan(xd[2])
    # the finite one is the root below the fold
    assert abs(xd[0] * (1 + k * xd[0] ** 2) - 1.0) < 1e-12 and xd[0] < 1 / np.sqrt(0.15)


@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_project_jacobian_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    cam = random_ccd(rng)
    P = visible_grid(cam, pitch=40.0)[:12]
    P[:, 2] = rng.uniform(-5, 5, len(P))  # off-plane too: the Jacobian is for any 3-D point
    _, J, Jp = cam.project_jacobian(P)
    p0 = cam.params
    h = np.abs(p0) * 1e-6 + 1e-7
    h[1] = 1e-8  # kappa1 ~1e-3
    num = _fd(lambda p: TsaiCamera.from_params(cam.sensor, p).project(P), p0, h)
    scale = np.abs(num).max(axis=(0, 1)) + 1e-12
    assert np.all(np.abs(J - num).max(axis=(0, 1)) / scale < TOL["jacobian_rel"])
    nump = np.stack([_fd(lambda x: cam.project(x[None])[0], P[i], 1e-4) for i in range(len(P))])
    assert np.abs(Jp - nump).max() / np.abs(nump).max() < TOL["jacobian_rel"]


def test_euler_matches_willson_convention():
    # Willson's r1..r9 for R = Rz Ry Rx, written out
    rx, ry, rz = 0.3, -0.2, 1.1
    cx, sx_, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    W = np.array([[cy * cz, cz * sx_ * sy - cx * sz, sx_ * sz + cx * cz * sy],
                  [cy * sz, sx_ * sy * sz + cx * cz, cx * sy * sz - cz * sx_],
                  [-sy, cy * sx_, cx * cy]])
    assert np.allclose(K.euler_to_matrix(rx, ry, rz), W, rtol=0, atol=TOL["euler_matrix_abs"])
    assert np.allclose(K.matrix_to_euler(W), (rx, ry, rz), rtol=0, atol=TOL["euler_angle_abs"])


def test_mm_per_pixel_is_local_scale():
    cam = random_ccd(np.random.default_rng(3))
    px = np.array([[320.0, 240.0], [100.0, 80.0]])
    s = cam.mm_per_pixel_on_plane(px)
    # area of a pixel's footprint from the back-projected corners of a 1-px square (second order)
    for (c, r), si in zip(px, s):
        q = cam.unproject_to_plane(np.array([[c - 0.5, r - 0.5], [c + 0.5, r - 0.5], [c + 0.5, r + 0.5],
                                             [c - 0.5, r + 0.5]]))
        x, y = q[:, 0], q[:, 1]
        area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        assert abs(np.sqrt(area) - si) / si < 1e-3


def test_to_dict_from_dict_roundtrip_and_keys():
    cam = random_ccd(np.random.default_rng(5))
    d = cam.to_dict()
    for k in ("f", "kappa1", "R", "T", "cx", "cy", "sx", "ncx", "nfx", "dx", "dy"):
        assert k in d
    cam2 = TsaiCamera.from_dict(d)
    np.testing.assert_array_max_ulp(cam2.params, cam.params, maxulp=TOL["json_roundtrip_ulp"])
    with pytest.raises(KeyError, match="kappa1"):
        TsaiCamera.from_dict({k: v for k, v in d.items() if k != "kappa1"})


def test_points_behind_camera_are_nan():
    cam = random_ccd(np.random.default_rng(1))
    behind = cam.center_world - 100 * cam.R[2]  # 100 mm behind, on the axis
    assert np.isnan(cam.project(behind[None])).all()


def test_bad_model_inputs():
    with pytest.raises(ValueError, match="R must be a rotation"):
        TsaiCamera(PULNIX, 12.0, 0.0, np.diag([1.0, 1.0, 2.0]), [0, 0, 100], 320, 240)
    with pytest.raises(ValueError, match="R must be a rotation"):
        TsaiCamera(PULNIX, 12.0, 0.0, np.diag([1.0, 1.0, -1.0]), [0, 0, 100], 320, 240)
    with pytest.raises(ValueError, match="f must be > 0"):
        TsaiCamera(PULNIX, -1.0, 0.0, np.eye(3), [0, 0, 100], 320, 240)
    with pytest.raises(ValueError, match="T must have shape"):
        TsaiCamera(PULNIX, 12.0, 0.0, np.eye(3), [0, 0], 320, 240)
    with pytest.raises(ValueError, match="dx must be > 0"):
        SensorConstants(dx=0.0, dy=0.01, ncx=1, nfx=1)
    cam = TsaiCamera(PULNIX, 12.0, 0.0, np.eye(3), [0, 0, 100], 320, 240)
    with pytest.raises(ValueError, match="points_world must have shape"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="points_world contains"):
        cam.project(np.array([[0.0, np.nan, 0.0]]))


def test_sensor_constants():
    s = SensorConstants(dx=0.01, dy=0.012, ncx=600, nfx=640, sx=1.01)
    assert s.dpx == pytest.approx(0.01 * 600 / 640) and s.dpy == 0.012


@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_rays_world_reproject(seed):
    rng = np.random.default_rng(seed)
    cam = random_ccd(rng)
    px = np.column_stack([rng.uniform(0, 639, 30), rng.uniform(0, 479, 30)])
    o, d = cam.rays_world(px)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    pts = o + rng.uniform(50, 900, (30, 1)) * d
    assert np.abs(cam.project(pts) - px).max() < TOL["roundtrip_px"]
