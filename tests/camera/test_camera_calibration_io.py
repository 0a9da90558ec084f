"""Calibration JSON files: round trip, atomic no-overwrite, validation messages."""

import json

import numpy as np
import pytest
from camera_scenes import pins, random_ccd, random_xray, visible_grid
from tolerances import TOL

from foodvision.camera import LineScanCamera, TsaiCamera, calibrate_linescan, calibrate_tsai
from foodvision.io.calibration import (
    FORMAT,
    CalibrationFileError,
    calibration_to_dict,
    load_calibration,
    save_calibration,
    validate_calibration,
)


@pytest.fixture(scope="module")
def tsai_cal():
    cam = random_ccd(np.random.default_rng(0))
    P = visible_grid(cam, pitch=20.0)
    rng = np.random.default_rng(1)
    return calibrate_tsai(P, cam.project(P) + rng.normal(0, 0.2, (len(P), 2)), cam.sensor, 320, 240)


@pytest.fixture(scope="module")
def xray_cal():
    cam = random_xray(np.random.default_rng(0))
    P = pins()
    return calibrate_linescan(P, cam.project(P) + np.random.default_rng(2).normal(0, 0.3, len(P)))


def test_roundtrip_tsai(tmp_path, tsai_cal):
    p = save_calibration(tmp_path / "a1.json", tsai_cal, name="A1", extra={"frame": 17})
    rec = load_calibration(p)
    assert rec.kind == "tsai" and rec.name == "A1" and rec.extra == {"frame": 17}
    assert isinstance(rec.camera, TsaiCamera)
    # R is stored and read back bit for bit (TsaiCamera keeps an orthonormal R as given, no SVD), and the
    # Euler angles are recomputed from it by the same code: the parameters round-trip to the ulp bound
    np.testing.assert_array_max_ulp(rec.camera.params, tsai_cal.camera.params, maxulp=TOL["json_roundtrip_ulp"])
    np.testing.assert_array_equal(rec.camera.R, tsai_cal.camera.R)
    assert rec.std == pytest.approx(tsai_cal.std)
    assert np.allclose(rec.covariance, tsai_cal.covariance)
    assert rec.input_hash == tsai_cal.input_hash
    d = json.loads(p.read_text())
    assert d["format"] == FORMAT and d["format_version"] == 1
    for k in ("units", "frames", "sensor", "parameters", "std", "errors", "input_hash"):
        assert k in d
    assert d["frames"]["from"] == "world" and d["frames"]["to"] == "cam"


def test_roundtrip_linescan_and_bare_camera(tmp_path, xray_cal):
    rec = load_calibration(save_calibration(tmp_path / "x.json", xray_cal))
    assert isinstance(rec.camera, LineScanCamera)
    np.testing.assert_array_max_ulp(rec.camera.params, xray_cal.camera.params, maxulp=TOL["json_roundtrip_ulp"])
    assert rec.errors["px"]["rms"] == pytest.approx(xray_cal.errors["px"]["rms"])
    bare = load_calibration(save_calibration(tmp_path / "truth.json", xray_cal.camera))
    assert bare.std is None and bare.errors is None and bare.covariance is None


def test_never_overwrites_silently(tmp_path, xray_cal):
    p = save_calibration(tmp_path / "x.json", xray_cal)
    before = p.read_text()
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        save_calibration(p, xray_cal)
    assert p.read_text() == before
    save_calibration(p, xray_cal, overwrite=True)
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary left behind


def test_validation_names_every_problem(tsai_cal):
    d = calibration_to_dict(tsai_cal)
    validate_calibration(d)
    bad = json.loads(json.dumps(d))
    bad["format_version"] = 99
    del bad["parameters"]["kappa1"]
    bad["parameters"]["R"] = [[1, 0], [0, 1]]
    bad["std"]["f"] = -1.0
    bad["errors"]["px"]["rms"] = "x"
    bad["input_hash"] = "md5:abc"
    with pytest.raises(CalibrationFileError) as ei:
        validate_calibration(bad, source="cam.json")
    msg = str(ei.value)
    for needle in ("cam.json", "6 problem(s)", "'format_version' 99", "'parameters.kappa1' is missing",
                   "'parameters.R' must be a finite array of shape (3, 3)", "'std.f' must be a number >= 0",
                   "'errors.px.rms'", "'input_hash'"):
        assert needle in msg, (needle, msg)


def test_invalid_files(tmp_path, tsai_cal):
    p = tmp_path / "broken.json"
    p.write_text("{not json")
    with pytest.raises(CalibrationFileError, match="not a JSON file"):
        load_calibration(p)
    p.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(CalibrationFileError, match="'format' must be 'foodvision.calibration'"):
        load_calibration(p)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_calibration(tmp_path / "missing.json")
    d = calibration_to_dict(tsai_cal)
    d["parameters"]["R"] = (2 * np.eye(3)).tolist()  # right shape, not a rotation
    p.write_text(json.dumps(d))
    with pytest.raises(CalibrationFileError, match="do not make a valid camera: R must be a rotation"):
        load_calibration(p)
    d = calibration_to_dict(tsai_cal)
    d["kind"] = "fisheye"
    with pytest.raises(CalibrationFileError, match="'kind' must be 'tsai' or 'linescan'"):
        validate_calibration(d)
    with pytest.raises(TypeError, match="calibration must be"):
        calibration_to_dict({"f": 1})
