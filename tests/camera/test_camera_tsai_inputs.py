"""Tsai calibration refuses image points and principal points outside the frame, and duplicated target points."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from foodvision.camera import CalibrationError, SensorConstants, calibrate_tsai, select_tsai_model
from foodvision.cli import main

DATA = Path(__file__).resolve().parents[1] / "data" / "tsai-willson" / "cc_cd.dat"
SENSOR = SensorConstants(dx=0.023, dy=0.023, ncx=576, nfx=576)


@pytest.fixture(scope="module")
def willson():
    d = np.loadtxt(DATA)
    return d[:, :3], d[:, 3:]


def test_willson_still_calibrates(willson):
    P, px = willson
    cal = calibrate_tsai(P, px, SENSOR, 258, 204)
    assert np.isfinite(cal.camera.f)


@pytest.mark.parametrize("cx0, cy0", [(5000.0, 204.0), (-10.0, 204.0), (258.0, -3.0), (258.0, 5000.0)])
def test_principal_point_outside_the_frame_is_refused(willson, cx0, cy0):
    P, px = willson
    with pytest.raises(CalibrationError, match=r"initial principal point lies outside the frame"):
        calibrate_tsai(P, px, SENSOR, cx0, cy0)
    with pytest.raises(CalibrationError, match=r"initial principal point lies outside the frame"):
        select_tsai_model(P, px, SENSOR, cx0, cy0)


@pytest.mark.parametrize("col, row", [(5000.0, 100.0), (-40.0, 100.0), (300.0, -20.0), (300.0, 1e5)])
def test_pixels_far_outside_the_sensor_are_refused(willson, col, row):
    P, px = willson
    px = px.copy()
    px[7] = (col, row)
    with pytest.raises(CalibrationError, match=r"1 image point\(s\) lie outside the frame .* first point 7"):
        calibrate_tsai(P, px, SENSOR, 258, 204)


def test_image_size_bounds_the_rows(willson):
    P, px = willson  # rows reach 438
    with pytest.raises(CalibrationError, match=r"rows 0\.\.399"):
        calibrate_tsai(P, px, SENSOR, 258, 204, image_size=(576, 400))
    calibrate_tsai(P, px, SENSOR, 258, 204, image_size=(576, 500))


@pytest.mark.parametrize("same_pixel", [True, False])
def test_duplicated_points_are_refused(willson, same_pixel):
    """A duplicated point set would report standard deviations sqrt(2) too small."""
    P, px = willson
    P2 = np.vstack([P, P[:3]])
    px2 = np.vstack([px, px[:3] + (0.0 if same_pixel else 0.1)])
    with pytest.raises(CalibrationError, match=r"3 target point\(s\) appear more than once, e\.g\. rows \[0, 100\]"):
        calibrate_tsai(P2, px2, SENSOR, 258, 204)


def test_cli_cx_5000_is_a_message(tmp_path):
    r = CliRunner().invoke(main, ["calib", "tsai", str(DATA), "--ncx", "576", "--nfx", "576", "--dx", "0.023",
                                  "--dy", "0.023", "--cx", "5000", "--cy", "204", "--json"])
    assert r.exit_code == 1, r.output
    assert "outside the frame" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["calib", "tsai", str(DATA), "--ncx", "576", "--nfx", "576", "--dx", "0.023",
                                  "--dy", "0.023", "--cx", "258", "--cy", "204", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)
