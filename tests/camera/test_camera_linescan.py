"""X-ray line-scan camera: geometry, Jacobians, path length, calibration, Monte-Carlo, bad input."""

import math

import numpy as np
import pytest
from camera_scenes import pins, random_xray
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.camera import LINESCAN_PARAM_NAMES, CalibrationError, LineScanCamera, calibrate_linescan

seeds = st.integers(min_value=0, max_value=2**32 - 1)


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_from_geometry_places_detector_pixels(seed):
    rng = np.random.default_rng(seed)
    S = np.array([rng.uniform(-30, 30), -rng.uniform(400, 900)])
    O = np.array([rng.uniform(-300, 300), rng.uniform(20, 150)])
    e = np.array([rng.choice([-1.0, 1.0]), rng.uniform(-0.1, 0.1)])
    cam = LineScanCamera.from_geometry(S, O, e, pixel_mm=0.4)
    u = rng.uniform(0, 1279, 20)
    pts = O + (u * 0.4)[:, None] * (e / np.linalg.norm(e))
    assert np.abs(cam.project(pts) - u).max() < 1e-7
    assert np.allclose(cam.source_xy, S, atol=1e-9)
    # the text's sign convention: f' > 0 iff the index grows toward -x
    assert (cam.f > 0) == (e[0] < 0) and cam.index_direction == ("-x" if e[0] < 0 else "+x")
    # every point between source and detector projects where its ray hits the detector
    M = S + rng.uniform(0.2, 0.9, (20, 1)) * (pts - S)
    assert np.abs(cam.project(M) - u).max() < 1e-7


def test_source_is_minus_R_transpose_t_not_minus_t():
    cam = LineScanCamera(f=2000.0, u0=600.0, theta=0.05, tx=-12.0, ty=700.0)
    c, s = math.cos(0.05), math.sin(0.05)
    S = -np.array([[c, -s], [s, c]]) @ np.array([-12.0, 700.0])
    assert np.allclose(cam.source_xy, S)
    assert not np.allclose(cam.source_xy, [12.0, -700.0], atol=1.0)
    # the source projects nowhere; it is the ray origin: depth 0
    assert abs(cam.depth(S[None])[0]) < 1e-9


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_unproject_roundtrip(seed):
    cam = random_xray(np.random.default_rng(seed))
    u = np.random.default_rng(seed + 1).uniform(0, 1279, 25)
    d = cam.unproject(u)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    pts = cam.source_xy + 500.0 * d
    assert np.abs(cam.project(pts) - u).max() < TOL["roundtrip_px"]
    assert np.all(cam.depth(pts) > 0)


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_project_jacobian_matches_finite_differences(seed):
    cam = random_xray(np.random.default_rng(seed))
    P = pins(7)
    _, J, Jx = cam.project_jacobian(P)
    p0 = cam.params
    num = np.empty_like(J)
    for i in range(5):
        h = 1e-6 * max(abs(p0[i]), 1e-2)
        e = np.zeros(5)
        e[i] = h
        plus, minus = LineScanCamera.from_params(p0 + e).project(P), LineScanCamera.from_params(p0 - e).project(P)
        num[:, i] = (plus - minus) / (2 * h)
    scale = np.abs(num).max(axis=0)
    assert np.all(np.abs(J - num).max(axis=0) / scale < TOL["jacobian_rel"])
    numx = np.stack([(cam.project(P + [h, 0]) - cam.project(P - [h, 0])) / (2 * h) for h in [1e-4]] +
                    [(cam.project(P + [0, 1e-4]) - cam.project(P - [0, 1e-4])) / 2e-4], axis=-1)
    assert np.abs(Jx - numx).max() / np.abs(numx).max() < TOL["jacobian_rel"]


def _path_independent(cam, M):
    """Ray from the source along unproject(project(M)), intersected with the belt line Yw = 0."""
    S = cam.source_xy
    d = cam.unproject(cam.project(M))
    lam_m = (M[:, 0] - S[0]) * d[:, 0] + (M[:, 1] - S[1]) * d[:, 1]   # distance S -> M along the ray
    lam_belt = -S[1] / d[:, 1]                                          # distance S -> belt
    return lam_belt - lam_m


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_path_length_against_independent_ray(seed):
    rng = np.random.default_rng(seed)
    cam = random_xray(rng)
    M = np.column_stack([rng.uniform(-200, 200, 40), -rng.uniform(0.5, 80, 40)])
    D = cam.path_length(M)
    assert np.abs(D - _path_independent(cam, M)).max() < TOL["path_mm"] * 1e3
    # D >= height (the slanted ray is longer than the vertical), equal on the source's vertical
    assert np.all(D >= -M[:, 1] - 1e-9)
    below_source = np.array([[cam.source_xy[0], -25.0]])
    assert cam.path_length(below_source)[0] == pytest.approx(25.0, abs=1e-9)


def test_path_length_edge_cases():
    cam = LineScanCamera.from_geometry((0.0, -600.0), (256.0, 60.0), (-1.0, 0.0))
    D = cam.path_length(np.array([[10.0, 0.0], [10.0, 5.0], [0.0, -700.0], [0.0, -600.0]]))
    assert D[0] == 0.0 and D[1] == 0.0 and np.isnan(D[2]) and np.isnan(D[3])


def test_h_is_k_r_t_and_dict_roundtrip():
    cam = random_xray(np.random.default_rng(2))
    H = cam.H
    P = pins(5)
    hom = np.column_stack([P, np.ones(len(P))]) @ H.T
    assert np.allclose(hom[:, 0] / hom[:, 1], cam.project(P))
    d = cam.to_dict()
    for k in ("f", "u0", "theta", "tx", "ty", "H", "source_xy", "pixel_mm"):
        assert k in d
    cam2 = LineScanCamera.from_dict(d)
    assert np.allclose(cam2.params, cam.params) and cam2.pixel_mm == cam.pixel_mm


@settings(max_examples=25, deadline=None)
@given(seed=seeds)
def test_noise_free_recovery_both_mountings(seed):
    cam = random_xray(np.random.default_rng(seed))
    P = pins()
    cal = calibrate_linescan(P, cam.project(P), pixel_mm=0.4)
    rel = np.abs(cal.camera.params - cam.params) / (np.abs(cam.params) + 1e-3)
    assert rel.max() < TOL["exact_recovery_rel"]
    # the closed form (eq. 4.28-4.32 after the normalised DLT) is already exact without noise
    rel_lin = np.abs(cal.camera_linear.params - cam.params) / (np.abs(cam.params) + 1e-3)
    assert rel_lin.max() < TOL["exact_recovery_rel"]
    assert (cal.camera.f < 0) == any("f' < 0" in w for w in cal.warnings)
    # sign of H: every pin in front of the source
    assert np.all(cal.camera.depth(P) > 0)
    assert np.allclose(cal.H_dlt[1, :2] @ cal.H_dlt[1, :2], 1.0)


@pytest.mark.parametrize("seed", [21, 22])
def test_monte_carlo_spread_matches_predicted_std(seed):
    rng = np.random.default_rng(seed)
    cam = random_xray(rng)
    P = pins()
    clean = cam.project(P)
    est, pred = [], []
    for _ in range(150):
        cal = calibrate_linescan(P, clean + rng.normal(0, 0.4, len(P)))
        est.append(np.r_[cal.camera.params, cal.camera.source_xy])
        pred.append([cal.std[k] for k in LINESCAN_PARAM_NAMES + ("source_x", "source_y")])
    est, pred = np.array(est), np.array(pred)
    predicted = np.sqrt(np.mean(pred ** 2, axis=0))
    ratio = est.std(axis=0, ddof=1) / predicted
    tol = TOL["mc_std_ratio"]
    assert np.all((ratio > 1 / (1 + tol)) & (ratio < 1 + tol)), np.round(ratio, 3)
    truth = np.r_[cam.params, cam.source_xy]
    assert np.all(np.abs(est.mean(axis=0) - truth) / predicted < TOL["mc_bias_sigmas"])


def test_bad_inputs():
    cam = random_xray(np.random.default_rng(0))
    P = pins()
    u = cam.project(P)
    with pytest.raises(CalibrationError, match="at least 6 pins, got 5; give at least 6 pins spread"):
        calibrate_linescan(P[:5], u[:5])
    flat = np.column_stack([np.linspace(-100, 100, 10), np.full(10, -30.0)])
    with pytest.raises(CalibrationError, match="one height"):
        calibrate_linescan(flat, cam.project(flat))
    slanted = np.column_stack([np.linspace(-100, 100, 10), np.linspace(-50, -10, 10)])
    with pytest.raises(CalibrationError, match="one line"):
        calibrate_linescan(slanted, cam.project(slanted))
    bad = u.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="u contains 1 non-finite"):
        calibrate_linescan(P, bad)
    with pytest.raises(ValueError, match="mismatched array lengths: xy has 39, u has 38"):
        calibrate_linescan(P, u[:-1])
    with pytest.raises(ValueError, match="xy must have shape"):
        calibrate_linescan(np.zeros((10, 3)), np.zeros(10))
    with pytest.raises(ValueError, match="pixel_mm must be > 0"):
        calibrate_linescan(P, u, pixel_mm=0)
    with pytest.raises(ValueError, match="f must be non-zero"):
        LineScanCamera(0.0, 1, 0, 0, 1)
    with pytest.raises(ValueError, match="source_xy lies on the detector line"):
        LineScanCamera.from_geometry((0, 60), (256, 60), (-1, 0))


def test_near_degenerate_pin_layout_warns():
    # two rows of pins 0.5 mm apart in height: f' and the depth barely separate
    cam = random_xray(np.random.default_rng(5))
    rng = np.random.default_rng(6)
    thin = pins(heights=(-30.0, -29.5))
    cal = calibrate_linescan(thin, cam.project(thin) + rng.normal(0, 0.3, len(thin)))
    assert cal.std["f"] > 0.1 * abs(cal.camera.f)
    assert any("near-degenerate pin layout" in w for w in cal.warnings)
    good = pins()
    cal = calibrate_linescan(good, cam.project(good) + rng.normal(0, 0.3, len(good)))
    assert not any("near-degenerate" in w for w in cal.warnings)


def test_pins_on_both_sides_of_the_source_raise():
    cam = LineScanCamera.from_geometry((0.0, -600.0), (256.0, 60.0), (-1.0, 0.0))
    P = np.vstack([pins(), [[50.0, -900.0], [-80.0, -1000.0]]])  # two "pins" above the source
    hom = np.column_stack([P, np.ones(len(P))]) @ cam.H.T
    with pytest.raises(CalibrationError, match="both sides of the source"):
        calibrate_linescan(P, hom[:, 0] / hom[:, 1])
