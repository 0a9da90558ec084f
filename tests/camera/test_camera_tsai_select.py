"""Weak data: undetermined parameters are flagged with a fix; the model choice follows predicted out-of-sample error."""

import warnings

import numpy as np
import pytest
from camera_scenes import PULNIX, visible_grid
from conftest import DATA
from tolerances import TOL

from foodvision.camera import (
    TSAI_MODELS,
    CalibrationWarning,
    SensorConstants,
    TsaiCamera,
    calibrate_tsai,
    select_tsai_model,
)

WILLSON = DATA / "tsai-willson"
WILLSON_SENSOR = SensorConstants(dx=0.023, dy=0.023, ncx=576, nfx=576)


@pytest.fixture(scope="module")
def willson():
    d = np.loadtxt(WILLSON / "cc_cd.dat")
    return d[:, :3], d[:, 3:]


def _quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        return fn(*a, **k)


def test_willson_choice_is_the_full_model_with_willsons_numbers(willson):
    P, px = willson
    full = _quiet(calibrate_tsai, P, px, WILLSON_SENSOR, 258.0, 204.0)
    ch = _quiet(select_tsai_model, P, px, WILLSON_SENSOR, 258.0, 204.0)
    sel = ch.model_selection
    assert sel["chosen"] == "full" and sel["fixed"] == [] and ch.fixed == ()
    # the same camera and errors as the plain calibration (Willson's regression numbers unchanged)
    np.testing.assert_array_equal(ch.camera.params, full.camera.params)
    assert ch.errors["px"]["rms"] == full.errors["px"]["rms"]
    assert ch.errors["px"]["rms"] <= TOL["willson_rms_px"] * (1 + TOL["willson_rms_rel"])
    assert set(sel["candidates"]) == set(TSAI_MODELS)
    assert "full model predicts best" in sel["reason"]
    # Willson's points determine every parameter: nothing flagged
    assert full.undetermined == [] and sel["full_undetermined"] == []
    d = ch.to_dict()
    assert d["model_selection"]["chosen"] == "full" and d["fixed"] == [] and d["undetermined"] == []


def _sparse_central(rng, n_side=4, extent=40.0, tilt_deg=20.0, noise=0.3):
    """A small target (n_side^2 points, +-extent mm) in the middle of a 640 x 480 frame, seen 500 mm away.

    The lens has little distortion and a principal point within 4 px of the sensor centre, as most do;
    held-out points cover the whole frame (on the same plane) with the same noise.
    """
    t = np.radians(tilt_deg)
    cam = TsaiCamera.look_at(PULNIX, 8.0, rng.uniform(-3e-4, 3e-4), eye=[0.0, -500 * np.sin(t), -500 * np.cos(t)],
                             target=[0, 0, 0], up=[0, -1, 0], cx=320 + rng.uniform(-4, 4), cy=240 + rng.uniform(-4, 4))
    g = np.linspace(-extent, extent, n_side)
    X, Y = np.meshgrid(g, g)
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    Ph = visible_grid(cam, pitch=20.0, extent=600)
    return cam, P, cam.project(P) + rng.normal(0, noise, (len(P), 2)), Ph, \
        cam.project(Ph) + rng.normal(0, noise, (len(Ph), 2))


def test_sparse_central_target_flags_undetermined_parameters_and_how_to_fix_them():
    cam, P, px, _, _ = _sparse_central(np.random.default_rng(7))
    with pytest.warns(CalibrationWarning, match="not determined by these points"):
        cal = calibrate_tsai(P, px, PULNIX, 320, 240)
    flagged = {u["parameter"]: u for u in cal.undetermined}
    assert {"kappa1", "cx", "cy"} <= set(flagged)
    assert "corner" in flagged["kappa1"]["fix"] and "tilt" in flagged["cx"]["fix"]
    assert all(u["effect_px"] > 0 for u in cal.undetermined)
    # held fixed, a parameter is no longer flagged
    cal2 = _quiet(calibrate_tsai, P, px, PULNIX, 320, 240, fixed=("kappa1", "cx", "cy"))
    assert not {"kappa1", "cx", "cy"} & {u["parameter"] for u in cal2.undetermined}


def test_fixed_parameters_are_held_and_have_zero_std():
    cam, P, px, _, _ = _sparse_central(np.random.default_rng(3))
    cal = _quiet(calibrate_tsai, P, px, PULNIX, 321.5, 238.0, fixed=("cx", "kappa1", "cy"))
    assert cal.fixed == ("kappa1", "cx", "cy")
    assert cal.camera.kappa1 == 0.0 and cal.camera.cx == 321.5 and cal.camera.cy == 238.0
    assert cal.std["kappa1"] == cal.std["cx"] == cal.std["cy"] == 0.0 and cal.std["f"] > 0
    assert np.all(cal.covariance[1] == 0) and np.all(cal.covariance[:, 8] == 0)
    with pytest.raises(ValueError, match="fixed must name parameters among"):
        calibrate_tsai(P, px, PULNIX, 320, 240, fixed=("f",))


def test_sparse_central_targets_choose_reduced_models_that_predict_better():
    """Monte-Carlo over random sparse central scenes: reduced models are chosen and do better held-out.

    Held out: new points over the whole frame with the same noise.  Per scene, the chosen model is never worse
    than the full one by more than the noise of the comparison (3 standard errors of the paired per-point
    difference); over the scenes, reduced models are chosen most of the time and cut the frame error.
    """
    rng = np.random.default_rng(2026)
    chosen, e_full, e_chosen = [], [], []
    for _ in range(8):
        cam, P, px, Ph, pxh = _sparse_central(rng)
        full = _quiet(calibrate_tsai, P, px, PULNIX, 320, 240)
        ch = _quiet(select_tsai_model, P, px, PULNIX, 320, 240, image_size=(640, 480))
        chosen.append(ch.model_selection["chosen"])
        d_full = np.sum((full.camera.project(Ph) - pxh) ** 2, axis=1)
        d_ch = np.sum((ch.camera.project(Ph) - pxh) ** 2, axis=1)
        diff = d_ch - d_full
        assert diff.mean() <= 3 * diff.std(ddof=1) / np.sqrt(len(diff)) + 1e-12, ch.model_selection["reason"]
        e_full.append(np.sqrt(d_full.mean()))
        e_chosen.append(np.sqrt(d_ch.mean()))
        if chosen[-1] != "full":
            assert ch.fixed and "fixed" in ch.model_selection["reason"]
            assert any("model selection" in w for w in ch.warnings)
    assert sum(c != "full" for c in chosen) >= len(chosen) // 2, chosen
    assert np.mean(e_chosen) <= TOL["select_frame_gain"] * np.mean(e_full), (e_chosen, e_full)


def test_selection_input_checks():
    cam, P, px, _, _ = _sparse_central(np.random.default_rng(1))
    with pytest.raises(ValueError, match="models must be among"):
        select_tsai_model(P, px, PULNIX, 320, 240, models=("tiny",))
    with pytest.raises(ValueError, match="n_folds"):
        select_tsai_model(P, px, PULNIX, 320, 240, n_folds=1)
    with pytest.raises(ValueError, match="margin"):
        select_tsai_model(P, px, PULNIX, 320, 240, margin=-1)
    calls = []
    _quiet(select_tsai_model, P, px, PULNIX, 320, 240, models=("full", "fixed-centre"), n_folds=4,
           progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (10, 10) and [c[0] for c in calls] == list(range(1, 11))
