"""What calibrations raise and warn: one CalibrationError, a CalibrationWarning for every caveat."""

import warnings

import numpy as np
import pytest
from camera_scenes import PULNIX, visible_grid

from foodvision.camera import CalibrationError, CalibrationWarning, TsaiCamera, calibrate_linescan, calibrate_tsai
from foodvision.camera._solver import BIG_RESIDUAL, guard_nonfinite


def test_one_error_class_importable_from_every_former_place():
    from foodvision.camera import errors, linescan, tsai
    assert tsai.CalibrationError is errors.CalibrationError is CalibrationError
    assert linescan.CalibrationError is CalibrationError
    assert issubclass(CalibrationError, ValueError) and issubclass(CalibrationWarning, UserWarning)
    for name in tsai.__all__:
        assert hasattr(tsai, name)


def test_tsai_caveats_are_warned_and_listed():
    cam = TsaiCamera.look_at(PULNIX, 12.0, 1e-3, eye=[3.0, -30.0, -400.0], target=[0.0, -30.0, 0.0],
                             up=[0.0, -1.0, 0.0], cx=320.0, cy=240.0)
    P = visible_grid(cam, pitch=10.0)
    with pytest.warns(CalibrationWarning, match="parallel to the image plane") as rec:
        cal = calibrate_tsai(P, cam.project(P) + np.random.default_rng(0).normal(0, 0.1, (len(P), 2)), PULNIX,
                             320, 240)
    assert [str(w.message) for w in rec if w.category is CalibrationWarning] == cal.warnings
    # the warning points at the caller, not inside the library
    assert all(w.filename == __file__ for w in rec if w.category is CalibrationWarning)


def test_warnings_can_become_errors():
    cam = TsaiCamera.look_at(PULNIX, 12.0, 1e-3, eye=[3.0, -30.0, -400.0], target=[0.0, -30.0, 0.0],
                             up=[0.0, -1.0, 0.0], cx=320.0, cy=240.0)
    P = visible_grid(cam, pitch=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        with pytest.raises(CalibrationWarning):
            calibrate_tsai(P, cam.project(P), PULNIX, 320, 240)


def test_linescan_caveats_are_warned():
    xy = np.column_stack([np.linspace(-100, 100, 12), np.tile([-10.0, -10.5], 6)])
    from foodvision.camera import LineScanCamera
    cam = LineScanCamera.from_geometry([0.0, -700.0], [250.0, 300.0], [-1.0, 0.0])
    with pytest.warns(CalibrationWarning, match="near-degenerate pin layout"):
        cal = calibrate_linescan(xy, cam.project(xy) + np.random.default_rng(1).normal(0, 0.3, 12))
    assert any("near-degenerate" in w for w in cal.warnings)


def test_guard_keeps_the_solver_out_of_nan():
    r = np.array([1.0, np.nan, 2.0])
    J = np.array([[1.0, np.inf], [np.nan, 2.0], [3.0, 4.0]])
    r2, J2 = guard_nonfinite(r, J)
    assert r2.tolist() == [1.0, BIG_RESIDUAL, 2.0]
    assert J2.tolist() == [[1.0, 0.0], [0.0, 0.0], [3.0, 4.0]]
