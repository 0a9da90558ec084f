"""Calibration of the whole rig from the twin's images: its acceptance criteria and its error paths."""

import json

import cv2
import numpy as np
import pytest
from tolerances import TOL

from foodvision.io.recording import MissingFrameError
from foodvision.rig.calibrate import calibrate_ccd_from_frame, calibrate_rig
from foodvision.rig.compare import compare_to_truth
from foodvision.rig.coplanarity import laser_points
from foodvision.rig.dots import DotMatchError
from foodvision.rig.xray_features import FaceDetectionError
from foodvision.sim.rig import default_rig
from foodvision.sim.twin import LiveSource


def _as_json(cal):
    return json.loads(json.dumps(cal.to_dict(), default=lambda o: np.asarray(o).tolist()))


def test_default_rig_meets_table_4_3_and_truth(default_calibration, live_pass):
    cal, rig = default_calibration
    assert set(cal.errors) == {"A1", "A2", "B1", "B2", "xray", "combined"}
    for e in cal.errors.values():
        assert set(e) >= {"px", "mm"} and set(e["px"]) >= {"mean", "rms", "std", "max"}
    # feature noise like the text's (table 4.1)
    for n in ("A1", "A2", "B1", "B2"):
        assert TOL["rig_ccd_rms_px_low"] <= cal.errors[n]["px"]["rms"] <= TOL["rig_ccd_rms_px_high"]
    assert cal.errors["combined"]["mm"]["rms"] <= TOL["rig_combined_rms_mm"]
    cmp = compare_to_truth(rig, live_pass.truth())
    assert cmp["mapping_mm"]["all"] <= TOL["rig_mapping_vs_truth_rms_mm"]
    for n in ("A1", "A2", "B1", "B2"):
        assert cmp["mapping_mm"][n] <= TOL["rig_mapping_vs_truth_rms_mm"]
        assert cmp["n_pixels"][n] > 500
    # RIG.json and truth.json share the schema
    truth = live_pass.truth()
    for n in truth["ccd"]:
        assert set(truth["ccd"][n]) - {"width", "height"} <= set(rig["ccd"][n])
    assert set(truth["xray"]) - {"n_pixels", "index_direction"} <= set(rig["xray"])


def test_wrong_frame_gives_a_measurably_worse_calibration(default_calibration, live_pass):
    cal, rig = default_calibration
    good = compare_to_truth(rig, live_pass.truth())
    # the adjacent frame: the face 0.4 mm off the laser plane (A one tick late, B one tick early)
    wrong = {n: t + (1 if n[0] == "A" else -1) for n, t in cal.frames.items()}
    # the text's method: the face in the chosen frame is taken as the laser plane
    bad_cal = calibrate_rig(live_pass, frames=wrong, coplanarity=False, compensate_frame_offset=False)
    bad = compare_to_truth(_as_json(bad_cal), live_pass.truth())
    for n in ("A1", "A2", "B1", "B2"):
        assert bad["world_mm"][n] > TOL["rig_wrong_frame_factor"] * good["world_mm"][n]
    assert bad["mapping_mm"]["all"] > good["mapping_mm"]["all"]
    # the face's crossing in the X-ray image says how far off the plane that frame was: compensated, the
    # same wrong frames give a calibration within the acceptance tolerance again
    fixed_cal = calibrate_rig(live_pass, frames=wrong, coplanarity=False)
    assert all(abs(abs(v) - 0.4) < 0.05 for v in fixed_cal.frame_offset_mm.values())
    fixed = compare_to_truth(_as_json(fixed_cal), live_pass.truth())
    assert fixed["mapping_mm"]["all"] <= TOL["rig_mapping_vs_truth_rms_mm"]
    for n in ("A1", "A2", "B1", "B2"):
        assert fixed["world_mm"][n] < bad["world_mm"][n] / TOL["rig_wrong_frame_factor"]


def test_misdetected_dot_is_rejected_and_reported(live_pass, default_calibration):
    cal, _ = default_calibration
    r = cal.ccd["A2"]
    frame = live_pass.ccd_frame("A2", r.tick).copy()
    k = len(r.match.pixels) // 2
    c, row = r.match.pixels[k]
    cv2.circle(frame, (int(round(c + 9)), int(round(row))), 6, 10, -1)  # dirt merging with one dot
    res = calibrate_ccd_from_frame(frame, live_pass.calibration_model, live_pass.rig["ccds"]["A2"], name="A2",
                                   tick=r.tick)
    dropped = [tuple(d["dot"]) for d in res.dropped]
    assert tuple(int(v) for v in r.match.ids[k]) in dropped
    assert len(dropped) <= 3
    assert res.calibration.errors["px"]["rms"] < TOL["rig_ccd_rms_px_high"]


class _Broken:
    """A source that misbehaves in one way; everything else passes through."""

    def __init__(self, src, *, missing=None, blank=None, no_xray=False):
        self.src, self.missing, self.blank, self.no_xray = src, missing, blank, no_xray
        self.rig, self.calibration_model, self.ticks, self.cameras = src.rig, src.calibration_model, src.ticks, \
            src.cameras

    def xray_lines(self):
        if self.no_xray:
            d, b = self.src.xray_references()
            return np.tile(b, (len(self.ticks), 1))
        return self.src.xray_lines()

    def xray_references(self):
        return self.src.xray_references()

    def __iter__(self):
        return iter(self.src)

    def ccd_frame(self, camera, tick):
        if self.missing and camera == self.missing:
            raise MissingFrameError(camera, tick, "frame was dropped during acquisition")
        if self.blank and camera == self.blank:
            return np.full((480, 640), 100, np.uint8)
        return self.src.ccd_frame(camera, tick)


def test_bad_inputs_name_camera_and_frame(live_pass):
    front = round(live_pass.twin.rig.face_ticks()["front"])
    back = round(live_pass.twin.rig.face_ticks()["back"])
    with pytest.raises(MissingFrameError, match=rf"camera A1, frame \(tick\) {front}"):
        calibrate_rig(_Broken(live_pass, missing="A1"), coplanarity=False)
    with pytest.raises(DotMatchError, match=rf"camera B2, frame \(tick\) {back}: only 0 dot"):
        calibrate_rig(_Broken(live_pass, blank="B2"), coplanarity=False)
    with pytest.raises(FaceDetectionError, match="not found"):
        calibrate_rig(_Broken(live_pass, no_xray=True), coplanarity=False)
    with pytest.raises(TypeError, match="source must implement"):
        calibrate_rig("REC")


def test_laser_misalignment_estimated_and_corrected(tmp_path):
    rig = default_rig()
    rig.laser.offset_mm, rig.laser.tilt_x, rig.laser.tilt_y = 0.6, 0.003, -0.001
    src = LiveSource.calibration_pass(rig, seed=2)
    cal = calibrate_rig(src)
    cp = cal.coplanarity
    assert abs(cp["offset_mm"] - 0.6) < TOL["rig_laser_offset_mm"]
    assert abs(cp["tilt_x"] - 0.003) < TOL["rig_laser_tilt_rad"]
    assert abs(cp["tilt_y"] + 0.001) < TOL["rig_laser_tilt_rad"]
    # correction: stripe pixels of true sheet points land back on the true points
    cam_true = rig.ccds["B1"].camera()
    X = np.linspace(-140, 0, 30)
    Y = np.linspace(-50, -5, 30)
    P = np.column_stack([X, Y, rig.laser.z_at(X, Y)])
    px = cam_true.project(P)
    cam = cal.ccd["B1"].calibration.camera
    Pc, dt = laser_points(cam, px, cp, pitch=rig.pitch_mm)
    P0, _ = laser_points(cam, px, None)
    err_c = np.sqrt(np.mean(np.sum((Pc - P) ** 2, axis=1)))
    err_0 = np.sqrt(np.mean(np.sum((P0 - P) ** 2, axis=1)))
    assert err_c < TOL["rig_laser_point_mm"] < err_0
    assert np.allclose(dt, -Pc[:, 2] / rig.pitch_mm)
    # the same correction built into the LUT cameras: pixel -> TRUE sheet point -> u' against the truth
    d = _as_json(cal)
    assert d["laser_sheet"]["applied"]
    cmp = compare_to_truth(d, src.truth())
    assert cmp["sheet_mapping_mm"]["all"] <= TOL["rig_mapping_vs_truth_rms_mm"]
    assert cmp["sheet_world_mm"]["all"] < TOL["rig_laser_point_mm"] < cmp["sheet_world_uncorrected_mm"]["all"]
    assert cmp["sheet_mapping_mm"]["all"] < cmp["sheet_mapping_uncorrected_mm"]["all"]
    # the saved tick-offset table: ticks from the frame to the X-ray line that sees the TRUE sheet point
    cal.save(tmp_path / "RIG.json")
    luts = np.load(tmp_path / "RIG.luts.npz")
    rows, cols = np.mgrid[0:480:16, 0:640:16]
    ok = np.isfinite(luts["B1_tick_offset"][rows, cols])
    px = np.column_stack([cols[ok], rows[ok]]).astype(float)
    P_true, dt_true = laser_points(cam_true, px, {"offset_mm": 0.6, "tilt_x": 0.003, "tilt_y": -0.001},
                                   pitch=rig.pitch_mm)
    assert ok.sum() > 300
    err = luts["B1_tick_offset"][rows, cols][ok] - dt_true
    assert np.abs(dt_true).mean() > 1.0  # the sheet is 1.5 ticks off: a real delay
    assert np.sqrt(np.mean(err ** 2)) < TOL["rig_laser_point_mm"] / rig.pitch_mm


def test_calibrate_reports_and_saves(default_calibration, live_pass, tmp_path):
    from foodvision.rig.calibrate import load_rig_calibration
    from foodvision.rig.report import write_report

    cal, _ = default_calibration
    path = cal.save(tmp_path / "RIG.json")
    with pytest.raises(FileExistsError):
        cal.save(tmp_path / "RIG.json")
    ccd, xray, d = load_rig_calibration(path)
    assert set(ccd) == {"A1", "A2", "B1", "B2"} and d["format"] == "foodvision-rig-calibration"
    luts = np.load(tmp_path / d["luts"])
    assert luts["A1_position"].shape == (480, 640)
    # an aligned sheet: the tick offset is the estimate's noise, far below one tick
    tick_offset = luts["A1_tick_offset"]
    assert tick_offset.shape == (480, 640) and np.nanmax(np.abs(tick_offset)) < 0.5
    assert set(d["ccd_laser_sheet"]) == set(d["ccd"]) and d["laser_sheet"]["applied"]
    page = write_report(cal, live_pass, tmp_path / "report")
    html = page.read_text()
    for needle in ("Table 4.1", "Table 4.2", "Table 4.3", "Fig. 4.14", "Fig. 4.15", "4.16-4.17", "4.18-4.19",
                   "Outliers dropped"):
        assert needle in html
    assert len(list((tmp_path / "report").glob("*.png"))) >= 6


def test_predicted_mapping_uncertainty_is_consistent_with_truth(default_calibration, live_pass):
    """mrcal-style: the first-order mapping sd predicts the size of the actual error against the truth."""
    cal, rig = default_calibration
    cmp = compare_to_truth(rig, live_pass.truth())
    pred = np.sqrt(np.mean([cal.uncertainty[n]["rms_mm"] ** 2 for n in ("A1", "A2", "B1", "B2")]))
    actual = np.sqrt(np.mean([cmp["mapping_mm"][n] ** 2 for n in ("A1", "A2", "B1", "B2")]))
    assert TOL["rig_unc_ratio_low"] < actual / pred < TOL["rig_unc_ratio_high"]
    for n in ("A1", "A2", "B1", "B2"):
        u = cal.uncertainty[n]
        assert u["rms_mm"] ** 2 == pytest.approx(u["ccd_part_mm"] ** 2 + u["xray_part_mm"] ** 2, rel=1e-6)
