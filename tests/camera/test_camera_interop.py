"""Export to OpenCV / ROS / HALCON / the line-scan format, import from OpenCV: read back by the other tools."""

import json
import math
import re

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from conftest import DATA
from tolerances import TOL

from foodvision.camera import LineScanCamera, SensorConstants, calibrate_tsai, interop
from foodvision.cli import main
from foodvision.io.atomic import atomic_write_text
from foodvision.io.calibration import save_calibration

WILLSON = DATA / "tsai-willson"
WILLSON_SENSOR = SensorConstants(dx=0.023, dy=0.023, ncx=576, nfx=576)
SIZE = (576, 384)


@pytest.fixture(scope="module")
def willson():
    d = np.loadtxt(WILLSON / "cc_cd.dat")
    with pytest.warns(UserWarning):
        cal = calibrate_tsai(d[:, :3], d[:, 3:], WILLSON_SENSOR, 258.0, 204.0)
    return d[:, :3], cal.camera


def _read_back(path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    out = {k: fs.getNode(k).mat() for k in ("camera_matrix", "distortion_coefficients", "rvec", "tvec")}
    out.update({k: fs.getNode(k).real() for k in ("image_width", "image_height", "fit_max_px", "fit_rms_px")})
    out["distortion_model"] = fs.getNode("distortion_model").string()
    fs.release()
    return out


def test_opencv_export_projects_willson_points_like_tsai(willson, tmp_path):
    P, cam = willson
    path = atomic_write_text(tmp_path / "w.yml", interop.opencv_yaml(cam, SIZE, name="W"))
    r = _read_back(path)
    assert (r["image_width"], r["image_height"]) == SIZE and r["distortion_model"] == "plumb_bob"
    assert r["distortion_coefficients"].shape == (1, 5) and r["distortion_coefficients"][0, 2:4].tolist() == [0, 0]
    proj, _ = cv2.projectPoints(np.ascontiguousarray(P).reshape(-1, 1, 3), r["rvec"], r["tvec"], r["camera_matrix"],
                                r["distortion_coefficients"])
    err = np.abs(proj.reshape(-1, 2) - cam.project(P)).max()
    assert err <= TOL["opencv_project_px"], err
    # the fit error written beside the coefficients bounds what projectPoints shows
    assert 0 < r["fit_rms_px"] <= r["fit_max_px"] <= TOL["opencv_project_px"]
    assert err <= r["fit_max_px"] * 1.5 + 1e-9


def test_opencv_undistortion_map_agrees_with_ours(willson):
    _, cam = willson
    ocv = interop.opencv_intrinsics(cam, SIZE)
    mx, my = cv2.initUndistortRectifyMap(ocv.camera_matrix, ocv.distortion, None, ocv.camera_matrix, SIZE,
                                         cv2.CV_32FC1)
    ox, oy = interop.undistortion_map(cam, SIZE)
    assert mx.shape == ox.shape == (SIZE[1], SIZE[0])
    inside = (ox >= 0) & (ox <= SIZE[0] - 1) & (oy >= 0) & (oy <= SIZE[1] - 1)
    assert inside.mean() > 0.9
    d = np.hypot(mx - ox, my - oy)[inside]
    assert d.max() <= TOL["opencv_undistort_map_px"], d.max()
    # and remapping an image with either map gives the same picture (smooth test pattern)
    yy, xx = np.mgrid[0:SIZE[1], 0:SIZE[0]]
    img = (127 + 100 * np.sin(xx / 17.0) * np.cos(yy / 23.0)).astype(np.float32)
    a = cv2.remap(img, mx, my, cv2.INTER_LINEAR)
    b = cv2.remap(img, ox, oy, cv2.INTER_LINEAR)
    core = inside.copy()
    core[:2] = core[-2:] = False
    core[:, :2] = core[:, -2:] = False
    assert np.abs(a - b)[core].max() < 0.2


def test_ros_camera_info_parses_into_the_documented_fields(willson):
    _, cam = willson
    d = yaml.safe_load(interop.ros_camera_info_yaml(cam, SIZE, name="W"))
    assert d["image_width"] == SIZE[0] and d["image_height"] == SIZE[1] and d["camera_name"] == "W"
    assert d["distortion_model"] == "plumb_bob"
    K = np.array(d["camera_matrix"]["data"]).reshape(d["camera_matrix"]["rows"], d["camera_matrix"]["cols"])
    D = np.array(d["distortion_coefficients"]["data"])
    R = np.array(d["rectification_matrix"]["data"]).reshape(3, 3)
    Pm = np.array(d["projection_matrix"]["data"]).reshape(d["projection_matrix"]["rows"],
                                                          d["projection_matrix"]["cols"])
    ocv = interop.opencv_intrinsics(cam, SIZE)
    np.testing.assert_allclose(K, ocv.camera_matrix, rtol=1e-12)
    np.testing.assert_allclose(D, ocv.distortion, rtol=1e-12)
    assert np.array_equal(R, np.eye(3)) and Pm.shape == (3, 4)
    np.testing.assert_allclose(Pm[:, :3], K, rtol=1e-12)
    assert np.all(Pm[:, 3] == 0)
    s = cam.sensor
    assert K[0, 0] == pytest.approx(cam.f * s.sx / s.dpx) and K[1, 1] == pytest.approx(cam.f / s.dpy)


def _parse_halcon(text):
    return {m.group(1): float(m.group(2)) for m in re.finditer(r"^(\w+):\w+:\s*([-+0-9.eE]+);", text, re.M)}


def _rot(axis, deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    R = np.eye(3)
    R[i, i] = R[j, j] = c
    R[i, j], R[j, i] = (-s, s) if axis != 1 else (s, -s)
    return R


def test_halcon_division_export_projects_like_tsai(willson):
    P, cam = willson
    p = _parse_halcon(interop.halcon_cam_par_text(cam, SIZE))
    assert set(p) == {"Focus", "Kappa", "Sx", "Sy", "Cx", "Cy", "ImageWidth", "ImageHeight"}
    assert p["Focus"] == pytest.approx(cam.f * 1e-3) and (p["ImageWidth"], p["ImageHeight"]) == SIZE
    pose = interop.halcon_pose_text(cam)
    assert re.search(r"^f 0$", pose, re.M)
    r = [float(v) for v in re.search(r"^r (.*)$", pose, re.M).group(1).split()]
    t = np.array([float(v) for v in re.search(r"^t (.*)$", pose, re.M).group(1).split()])
    R = _rot(0, r[0]) @ _rot(1, r[1]) @ _rot(2, r[2])  # pose type 0: gba
    np.testing.assert_allclose(R, cam.R, atol=1e-9)
    np.testing.assert_allclose(t * 1e3, cam.T, rtol=1e-9)

    def halcon_project(kappa):
        Pc = (P * 1e-3) @ R.T + t  # metres
        u, v = p["Focus"] * Pc[:, 0] / Pc[:, 2], p["Focus"] * Pc[:, 1] / Pc[:, 2]
        g = 2.0 / (1.0 + np.sqrt(1.0 - 4.0 * kappa * (u * u + v * v)))
        return np.column_stack([g * u / p["Sx"] + p["Cx"], g * v / p["Sy"] + p["Cy"]])

    err = np.hypot(*(halcon_project(p["Kappa"]) - cam.project(P)).T)
    first_order = np.hypot(*(halcon_project(-cam.kappa1 * 1e6) - cam.project(P)).T)
    assert err.max() <= TOL["halcon_fit_px"], err.max()
    assert np.sqrt(np.mean(err ** 2)) <= np.sqrt(np.mean(first_order ** 2))
    fit = interop.halcon_division(cam, SIZE)
    assert fit["fit_max_px"] <= TOL["halcon_fit_px"]


def test_linescan_description_is_the_physical_layout():
    src, origin, direction = np.array([12.0, -700.0]), np.array([250.0, 80.0]), np.array([-1.0, 0.02])
    cam = LineScanCamera.from_geometry(src, origin, direction, pixel_mm=0.4)
    d = interop.linescan_description(cam, n_pixels=1280, name="xray")
    assert d["format"] == interop.LINESCAN_FORMAT and d["format_version"] == 1
    np.testing.assert_allclose(d["H"], cam.H)
    np.testing.assert_allclose(d["focal_spot_xy_mm"], src, atol=1e-9)
    det = d["detector"]
    np.testing.assert_allclose(det["origin_xy_mm"], origin, atol=1e-9)
    np.testing.assert_allclose(det["direction_xy"], direction / np.linalg.norm(direction), atol=1e-12)
    assert det["n_pixels"] == 1280 and det["pixel_mm"] == 0.4
    # rebuilding the camera from the documented geometry gives the same projection
    back = LineScanCamera.from_geometry(d["focal_spot_xy_mm"], det["origin_xy_mm"], det["direction_xy"],
                                        pixel_mm=det["pixel_mm"])
    xy = np.column_stack([np.linspace(-200, 200, 9), np.linspace(-50, 0, 9)])
    np.testing.assert_allclose(back.project(xy), cam.project(xy), atol=1e-9)
    # H as documented: s (u, 1) = H (X, Y, 1)
    h = np.column_stack([xy, np.ones(9)]) @ np.asarray(d["H"]).T
    np.testing.assert_allclose(h[:, 0] / h[:, 1], cam.project(xy), atol=1e-9)
    assert yaml.safe_load(yaml.safe_dump(d)) == json.loads(json.dumps(d))


def test_opencv_import_round_trip(willson, tmp_path):
    P, cam = willson
    path = atomic_write_text(tmp_path / "w.yml", interop.opencv_yaml(cam, SIZE))
    r = interop.read_opencv(path)
    assert r["image_size"] == SIZE
    back, fit = interop.tsai_from_opencv(r["camera_matrix"], r["distortion"], r["image_size"], WILLSON_SENSOR,
                                         r["rvec"], r["tvec"])
    assert fit["fit_max_px"] <= TOL["opencv_import_px"]
    assert np.abs(back.project(P) - cam.project(P)).max() <= TOL["opencv_import_px"]
    assert back.kappa1 == pytest.approx(cam.kappa1, rel=1e-3)
    with pytest.raises(ValueError, match="no skew"):
        K = r["camera_matrix"].copy()
        K[0, 1] = 5.0
        interop.tsai_from_opencv(K, r["distortion"], SIZE, WILLSON_SENSOR, r["rvec"], r["tvec"])
    (tmp_path / "bad.yml").write_text("%YAML:1.0\n---\nfoo: 1\n")
    with pytest.raises(ValueError, match="camera_matrix"):
        interop.read_opencv(tmp_path / "bad.yml")


def _fake_rig(tmp_path, cam):
    ccd = {n: {**cam.to_dict(), "width": 576, "height": 384} for n in ("A1", "B2")}
    xr = LineScanCamera.from_geometry([0.0, -700.0], [256.0, 80.0], [-1.0, 0.0])
    p = tmp_path / "RIG.json"
    p.write_text(json.dumps({"ccd": ccd, "xray": {**xr.to_dict(), "n_pixels": 1280}}))
    return p, xr


def test_cli_export_rig_cameras_and_import(willson, tmp_path):
    P, cam = willson
    rig, xr = _fake_rig(tmp_path, cam)
    run = CliRunner()
    r = run.invoke(main, ["calib", "export", str(rig), "--to", "opencv", "--out", str(tmp_path / "ocv"), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert set(d["cameras"]) == {"A1", "B2"} and d["cameras"]["A1"]["fit_max_px"] <= TOL["opencv_project_px"]
    assert _read_back(tmp_path / "ocv" / "A1.yml")["image_width"] == 576
    # never overwrite silently
    r = run.invoke(main, ["calib", "export", str(rig), "--to", "opencv", "--out", str(tmp_path / "ocv")])
    assert r.exit_code != 0 and "refusing to overwrite" in r.output
    r = run.invoke(main, ["calib", "export", str(rig), "--to", "ros", "--camera", "A1"])
    assert r.exit_code == 0 and yaml.safe_load(r.output)["camera_name"] == "A1"
    r = run.invoke(main, ["calib", "export", str(rig), "--to", "yaml", "--out", str(tmp_path / "x.yaml")])
    assert r.exit_code == 0, r.output
    xd = yaml.safe_load((tmp_path / "x.yaml").read_text())
    assert xd["detector"]["n_pixels"] == 1280 and np.allclose(xd["H"], xr.H)
    r = run.invoke(main, ["calib", "export", str(rig), "--to", "halcon", "--camera", "A1", "--out",
                          str(tmp_path / "A1.dat")])
    assert r.exit_code == 0 and (tmp_path / "A1.pose.dat").exists()
    r = run.invoke(main, ["calib", "export", str(rig), "--to", "opencv", "--camera", "xray"])
    assert r.exit_code != 0 and "CCD" in r.output
    # a calibration file: the image size comes from --size (or is assumed, and said)
    cal = save_calibration(tmp_path / "W.json", cam, name="W")
    r = run.invoke(main, ["calib", "export", str(cal), "--to", "opencv", "--out", str(tmp_path / "W.yml")])
    assert r.exit_code == 0 and "assumed" in r.output
    r = run.invoke(main, ["calib", "export", str(cal), "--to", "opencv", "--size", "576x384", "--out",
                          str(tmp_path / "W2.yml")])
    assert r.exit_code == 0 and "assumed" not in r.output
    # import it back and use it as the start of a Tsai calibration of Willson's points
    r = run.invoke(main, ["calib", "import", str(tmp_path / "W2.yml"), "--from", "opencv", "--dx", "0.023", "--dy",
                          "0.023", "--out", str(tmp_path / "imp.json"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["fit_max_px"] <= TOL["opencv_import_px"]
    pts = tmp_path / "pts.txt"
    np.savetxt(pts, np.loadtxt(WILLSON / "cc_cd.dat"))
    r = run.invoke(main, ["calib", "tsai", str(pts), "--start", str(tmp_path / "imp.json"), "--model", "full",
                          "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["errors"]["rms_px"] <= TOL["willson_rms_px"] * (1 + TOL["willson_rms_rel"])
    r = run.invoke(main, ["calib", "tsai", str(pts), "--json"])
    assert r.exit_code != 0 and "--ncx" in r.output


@pytest.mark.parametrize("k1", [-0.12, 0.05])
def test_import_of_a_plain_opencv_camera_reports_its_fit_error_truthfully(k1):
    """A camera calibrated in OpenCV (k1 only): Tsai's one term follows it to the reported fit error."""
    K = np.array([[820.0, 0.0, 315.0], [0.0, 818.0, 244.0], [0.0, 0.0, 1.0]])
    D = np.array([k1, 0.0, 0.0, 0.0, 0.0])
    rvec, tvec = np.array([0.3, -0.2, 0.05]), np.array([-20.0, 10.0, 600.0])
    sensor = SensorConstants(dx=0.0074, dy=0.0074, ncx=640, nfx=640)
    cam, fit = interop.tsai_from_opencv(K, D, (640, 480), sensor, rvec, tvec)
    assert cam.sensor.sx == pytest.approx(820.0 / 818.0) and cam.f == pytest.approx(818.0 * 0.0074)
    # target points whose images fill the frame
    px = interop.image_grid((640, 480), 15)
    und = cv2.undistortPoints(px.reshape(-1, 1, 2), K, D, None, None, K).reshape(-1, 2)
    cam0 = _pinhole_tsai(K, rvec, tvec, sensor)
    P = np.column_stack([cam0.unproject_to_plane(und), np.zeros(len(und))])
    ocv = cv2.projectPoints(P.reshape(-1, 1, 3), rvec, tvec, K, D)[0].reshape(-1, 2)
    err = np.hypot(*(cam.project(P) - ocv).T)
    assert err.max() <= fit["fit_max_px"] * 1.05 + 1e-6
    assert fit["fit_rms_px"] <= fit["fit_max_px"]


def _pinhole_tsai(K, rvec, tvec, sensor):
    """The distortion-free Tsai camera of an OpenCV K, rvec, tvec (to place target points)."""
    from foodvision.camera import TsaiCamera
    f = K[1, 1] * sensor.dpy
    s = SensorConstants(dx=sensor.dx, dy=sensor.dy, ncx=sensor.ncx, nfx=sensor.nfx, sx=K[0, 0] * sensor.dpx / f)
    return TsaiCamera(s, f, 0.0, cv2.Rodrigues(rvec)[0], tvec, K[0, 2], K[1, 2])
