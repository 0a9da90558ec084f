"""Laws of the laser-sheet correction built into the LUT cameras (chapter 7) and of the beam-frame shift."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.rig.coplanarity import laser_points, sheet_camera, shift_camera_z
from foodvision.sim.rig import default_rig

_PX = np.random.default_rng(0).uniform([0.0, 0.0], [640.0, 480.0], (400, 2))


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(["A1", "A2", "B1", "B2"]), z0=st.floats(-2.0, 2.0), tx=st.floats(-5e-3, 5e-3),
       ty=st.floats(-5e-3, 5e-3))
def test_sheet_camera_maps_pixels_to_the_sheet_points(name, z0, tx, ty):
    cam = default_rig().ccds[name].camera()
    plane = {"offset_mm": z0, "tilt_x": tx, "tilt_y": ty}
    P, _ = laser_points(cam, _PX, plane)
    xy = sheet_camera(cam, plane).unproject_to_plane(_PX)
    ok = np.isfinite(P).all(axis=1) & (np.abs(P[:, 0]) < 160.0) & (P[:, 1] > -100.0)
    assert ok.sum() > 100
    assert np.abs(xy[ok] - P[ok, :2]).max() < TOL["rig_sheet_camera_mm"]
    # and it is a real correction: the plain camera misses the sheet point by about z0 * tan(view angle)
    if abs(z0) > 0.5:
        assert np.abs(cam.unproject_to_plane(_PX)[ok] - P[ok, :2]).max() > 100 * TOL["rig_sheet_camera_mm"]


@given(dz=st.floats(-2.0, 2.0))
def test_shift_camera_z_moves_the_world_frame(dz):
    cam = default_rig().ccds["A1"].camera()
    X = np.array([[-60.0, -20.0, 0.0], [-90.0, -45.0, 1.0]])
    moved = shift_camera_z(cam, dz)
    np.testing.assert_allclose(moved.project(X + [0.0, 0.0, dz]), cam.project(X), atol=TOL["rig_exact"] * 1e3)


def test_sheet_camera_of_no_plane_is_the_camera_and_bad_planes_are_named():
    cam = default_rig().ccds["B2"].camera()
    assert sheet_camera(cam, None) is cam
    with pytest.raises(ValueError, match="plane must have 'offset_mm'"):
        sheet_camera(cam, {"offset_mm": 0.1})
    with pytest.raises(ValueError, match="finite"):
        sheet_camera(cam, {"offset_mm": np.nan, "tilt_x": 0.0, "tilt_y": 0.0})
    with pytest.raises(ValueError, match="dz_mm must be finite"):
        shift_camera_z(cam, np.inf)
