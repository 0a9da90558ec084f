"""Tsai coplanar calibration: Willson regression, recovery, Monte-Carlo uncertainty, bad input."""

import numpy as np
import pytest
from camera_scenes import PULNIX, random_ccd, visible_grid
from conftest import DATA
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.camera import TSAI_PARAM_NAMES, CalibrationError, SensorConstants, TsaiCamera, calibrate_tsai

WILLSON = DATA / "tsai-willson"
WILLSON_SENSOR = SensorConstants(dx=0.023, dy=0.023, ncx=576, nfx=576)


@pytest.fixture(scope="module")
def willson():
    d = np.loadtxt(WILLSON / "cc_cd.dat")
    return d[:, :3], d[:, 3:]


def test_willson_regression(willson):
    P, px = willson
    cal = calibrate_tsai(P, px, WILLSON_SENSOR, 258.0, 204.0)
    assert cal.errors["px"]["rms"] <= TOL["willson_rms_px"] * (1 + TOL["willson_rms_rel"])
    ratio = cal.camera.T[2] / cal.camera.f
    assert ratio == pytest.approx(TOL["willson_tz_over_f"], rel=TOL["willson_tz_over_f_rel"])
    # Willson's shipped model (cc_cpcc.dat) and its error: our pixel solve is at least as good
    v = np.loadtxt(WILLSON / "cc_cpcc.dat")
    shipped = TsaiCamera.from_euler(WILLSON_SENSOR, v[9], v[10], v[14], v[15], v[16], v[11:14], v[6], v[7])
    d_shipped = np.hypot(*(shipped.project(P) - px).T)
    assert cal.errors["px"]["rms"] <= np.sqrt(np.mean(d_shipped ** 2)) * (1 + 1e-9)
    # the pixel objective is the default and never worse than the text's eq. 4.20 in pixels
    assert cal.objective == "pixel"
    assert cal.alternatives["pixel"]["errors"]["px"]["rms"] <= cal.alternatives["tsai"]["errors"]["px"]["rms"]
    # distortion and principal point agree with Willson's within their standard deviations
    assert abs(cal.camera.kappa1 - v[10]) < 3 * cal.std["kappa1"]
    assert abs(cal.camera.cx - v[6]) < 3 * cal.std["cx"] and abs(cal.camera.cy - v[7]) < 3 * cal.std["cy"]
    # one coplanar view: the flat f/Tz valley is reported
    assert any("f and Tz" in w for w in cal.warnings)
    assert set(cal.std) == set(TSAI_PARAM_NAMES)
    assert cal.residuals_px.shape == (100, 2) and cal.covariance.shape == (10, 10)
    assert cal.input_hash.startswith("sha256:")


def test_non_coplanar_willson_data_is_refused_with_the_reason():
    d = np.loadtxt(WILLSON / "ncc_cd.dat")
    with pytest.raises(CalibrationError, match=r"world_points: the points are not coplanar \(3 distinct Zw values.*"
                                               "non-coplanar calibration"):
        calibrate_tsai(d[:, :3], d[:, 3:], WILLSON_SENSOR, 258.0, 204.0)


def test_willson_tsai_objective_option(willson):
    P, px = willson
    cal = calibrate_tsai(P, px, WILLSON_SENSOR, 258.0, 204.0, objective="tsai")
    assert cal.objective == "tsai"
    assert cal.camera.to_dict()["f"] == cal.alternatives["tsai"]["camera"]["f"]
    # the text's objective (eq. 4.20) also reaches Willson's error level
    assert cal.errors["px"]["rms"] <= TOL["willson_rms_px"] * (1 + TOL["willson_rms_rel"])
    assert cal.errors_tsai_objective["px"]["rms"] > 0


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(min_value=0, max_value=2**32 - 1))
def test_noise_free_recovery(seed):
    cam = random_ccd(np.random.default_rng(seed))
    P = visible_grid(cam)
    cal = calibrate_tsai(P, cam.project(P), cam.sensor, 320.0, 240.0)
    rel = np.abs(cal.camera.params - cam.params) / (np.abs(cam.params) + 1e-3)
    assert rel.max() < TOL["exact_recovery_rel"], dict(zip(TSAI_PARAM_NAMES, rel))
    assert cal.errors["px"]["max"] < 1e-6


def _monte_carlo(cam, n_trials, sigma, seed):
    rng = np.random.default_rng(seed)
    P = visible_grid(cam, pitch=10.0)
    clean = cam.project(P)
    est, pred = [], []
    for _ in range(n_trials):
        cal = calibrate_tsai(P, clean + rng.normal(0, sigma, clean.shape), cam.sensor, 320.0, 240.0)
        est.append(cal.camera.params)
        pred.append([cal.std[n] for n in TSAI_PARAM_NAMES])
    return np.array(est), np.array(pred)


def _predicted_std_at_truth(cam, sigma):
    P = visible_grid(cam, pitch=10.0)
    _, J, _ = cam.project_jacobian(P)
    J = J.reshape(-1, 10)
    return np.sqrt(np.diag(sigma ** 2 * np.linalg.inv(J.T @ J)))


def _linear_regime_camera(rng, sigma):
    """A random camera whose first-order uncertainty is small (std of f below 1 % of f).

    First-order covariance describes the spread only where the model is close to
    linear over that spread; a long lens seen from close by (weak perspective) leaves
    f, Tz and the angles so loosely determined that the spread follows the curved
    valley instead.  The test states the law where it holds.
    """
    while True:
        cam = random_ccd(rng, tilt_deg=(35.0, 55.0))
        if _predicted_std_at_truth(cam, sigma)[0] < 0.01 * cam.f:
            return cam


@pytest.mark.parametrize("seed", [11, 12])
def test_monte_carlo_spread_matches_predicted_std(seed):
    cam = _linear_regime_camera(np.random.default_rng(seed), 0.3)
    est, pred = _monte_carlo(cam, 150, 0.3, seed + 100)
    spread = est.std(axis=0, ddof=1)
    predicted = np.sqrt(np.mean(pred ** 2, axis=0))
    ratio = spread / predicted
    tol = TOL["mc_std_ratio"]
    assert np.all((ratio > 1 / (1 + tol)) & (ratio < 1 + tol)), dict(zip(TSAI_PARAM_NAMES, np.round(ratio, 3)))
    bias = np.abs(est.mean(axis=0) - cam.params) / predicted
    assert np.all(bias < TOL["mc_bias_sigmas"]), dict(zip(TSAI_PARAM_NAMES, np.round(bias, 3)))


@pytest.mark.parametrize("eye_x", [3.0, 0.0])
def test_degenerate_parallel_target_warns(eye_x):
    # target almost (eye_x = 3 mm: 0.4 deg) or exactly parallel to the image plane: f and Tz cannot be separated
    cam = TsaiCamera.look_at(PULNIX, 12.0, 1e-3, eye=[eye_x, -30.0, -400.0], target=[0.0, -30.0, 0.0],
                             up=[0.0, -1.0, 0.0], cx=320.0, cy=240.0)
    P = visible_grid(cam, pitch=10.0)
    rng = np.random.default_rng(0)
    cal = calibrate_tsai(P, cam.project(P) + rng.normal(0, 0.1, (len(P), 2)), cam.sensor, 320, 240)
    assert any("parallel to the image plane" in w for w in cal.warnings)
    if eye_x == 0.0:  # not determined at all: the reported std must say so (huge, never ~0)
        assert cal.std["f"] > 10 * cam.f and cal.std["Tz"] > 10 * abs(cam.T[2])


def test_eq_4_20_residual_jacobian_matches_finite_differences():
    from foodvision.camera.tsai_calibration import _tsai_residuals
    cam = random_ccd(np.random.default_rng(8))
    P = visible_grid(cam, pitch=40.0)
    px = cam.project(P) + np.random.default_rng(9).normal(0, 0.5, (len(P), 2))
    p0 = cam.params
    _, J = _tsai_residuals(p0, P, px, cam.sensor, jac=True)
    num = np.empty_like(J)
    for i in range(10):
        e = np.zeros(10)
        e[i] = 1e-9 if i == 1 else 1e-6 * max(abs(p0[i]), 1e-3)
        plus, minus = _tsai_residuals(p0 + e, P, px, cam.sensor), _tsai_residuals(p0 - e, P, px, cam.sensor)
        num[:, i] = (plus - minus) / (2 * e[i])
    assert np.all(np.abs(J - num).max(axis=0) / np.abs(num).max(axis=0) < TOL["jacobian_rel"])


def test_outlier_is_reported():
    cam = random_ccd(np.random.default_rng(4))
    P = visible_grid(cam, pitch=14.0)
    rng = np.random.default_rng(1)
    px = cam.project(P) + rng.normal(0, 0.2, (len(P), 2))
    px[7] += [6.0, -4.0]
    cal = calibrate_tsai(P, px, cam.sensor, 320, 240)
    assert 7 in cal.outliers


def _ok_data():
    cam = random_ccd(np.random.default_rng(7))
    P = visible_grid(cam, pitch=30.0)
    return cam, P, cam.project(P)


def test_bad_inputs():
    cam, P, px = _ok_data()
    s = cam.sensor
    with pytest.raises(CalibrationError, match="at least 5 points, got 4; give at least 5 non-collinear"):
        calibrate_tsai(P[:4], px[:4], s, 320, 240)
    line = np.column_stack([np.linspace(-50, 50, 10), np.full(10, -20.0), np.zeros(10)])
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate_tsai(line, cam.project(line), s, 320, 240)
    bad = px.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"pixels contains 1 non-finite"):
        calibrate_tsai(P, bad, s, 320, 240)
    badP = P.copy()
    badP[0, 0] = np.inf
    with pytest.raises(ValueError, match="world_points contains"):
        calibrate_tsai(badP, px, s, 320, 240)
    with pytest.raises(ValueError, match="mismatched array lengths: world_points has"):
        calibrate_tsai(P, px[:-1], s, 320, 240)
    off = P.copy()
    off[:, 2] = 5.0
    with pytest.raises(CalibrationError, match="coplanar but not on the plane Zw = 0"):
        calibrate_tsai(off, px, s, 320, 240)
    with pytest.raises(ValueError, match="objective must be 'pixel' or 'tsai'"):
        calibrate_tsai(P, px, s, 320, 240, objective="mle")
    with pytest.raises(ValueError, match="pixels must have shape"):
        calibrate_tsai(P, px[:, :1], s, 320, 240)
    with pytest.raises(TypeError, match="sensor must be a SensorConstants"):
        calibrate_tsai(P, px, {"dx": 1}, 320, 240)


def test_ty_magnitude_eq_4_12_and_vanishing_case():
    from foodvision.camera.tsai_calibration import _ty_magnitude
    R = TsaiCamera.from_euler(PULNIX, 12, 0, 0.4, -0.3, 1.2, [0, 0, 1], 0, 0).R
    for Ty in (0.5, 3.0, 250.0):
        r1p, r2p, r4p, r5p = R[0, 0] / Ty, R[0, 1] / Ty, R[1, 0] / Ty, R[1, 1] / Ty
        Sr = r1p ** 2 + r2p ** 2 + r4p ** 2 + r5p ** 2
        det = r1p * r5p - r2p * r4p
        text = np.sqrt((Sr - np.sqrt(Sr ** 2 - 4 * det ** 2)) / (2 * det ** 2))  # eq. 4.12 as printed
        assert _ty_magnitude(r1p, r2p, r4p, r5p) == pytest.approx(Ty, rel=1e-9)
        assert text == pytest.approx(Ty, rel=1e-6)
    # second column vanishes: |Ty| = (r1'^2 + r4'^2)^-1/2
    assert _ty_magnitude(0.3, 0.0, 0.4, 0.0) == pytest.approx(2.0)
    assert _ty_magnitude(0.0, 0.0, 0.6, 0.8) == pytest.approx(1.0)
    with pytest.raises(CalibrationError, match="C = 0"):
        _ty_magnitude(0.0, 0.0, 0.0, 0.0)


def test_both_branches_of_tsai_sign_rules_recover():
    # both branches of the f < 0 rule (step 5) and of the sign of Ty (step 3)
    seen_f, seen_ty = set(), set()
    for seed in range(30):
        cam = random_ccd(np.random.default_rng(1000 + seed))
        P = visible_grid(cam, pitch=20.0)
        cal = calibrate_tsai(P, cam.project(P), cam.sensor, 320.0, 240.0)
        seen_f.add(cal.steps["sign_rule_applied"])
        seen_ty.add(bool(cal.steps["linear"]["Ty"] < 0))  # Ty > 0 is tried first: < 0 means it was negated
        assert np.sign(cal.steps["linear"]["Ty"]) == np.sign(cam.T[1])
        assert np.allclose(cal.camera.R, cam.R, atol=1e-7)
        if seen_f == seen_ty == {True, False} and seed >= 5:
            break
    assert seen_f == {True, False} and seen_ty == {True, False}


def test_recovery_with_non_square_sensor_and_fixed_sx():
    # Ncx != Nfx, dx != dy and sx != 1 (all fixed, as Tsai's coplanar method requires)
    sensor = SensorConstants(dx=0.0083, dy=0.0081, ncx=752, nfx=640, sx=1.013)
    base = random_ccd(np.random.default_rng(42))
    cam = TsaiCamera(sensor, base.f, base.kappa1, base.R, base.T, base.cx, base.cy)
    P = visible_grid(cam)
    assert len(P) > 30
    cal = calibrate_tsai(P, cam.project(P), sensor, 320.0, 240.0)
    rel = np.abs(cal.camera.params - cam.params) / (np.abs(cam.params) + 1e-3)
    assert rel.max() < TOL["exact_recovery_rel"]
    assert cal.camera.sensor == sensor
