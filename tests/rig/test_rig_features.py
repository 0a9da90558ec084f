"""Faces and pin shadows in the X-ray image; dot detection and grid matching in CCD frames."""

import numpy as np
import pytest
from tolerances import TOL

from foodvision.rig.dots import DotMatchError, detect_dots, match_grid
from foodvision.rig.xray_features import FaceDetectionError, PinShadowError, find_faces, find_pin_shadows, select_frames
from foodvision.sim.rig import default_rig
from foodvision.sim.twin import LiveSource, RigTwin


def test_faces_found_at_the_true_ticks(live_pass, live_xray):
    f = find_faces(*live_xray)
    true = live_pass.twin.rig.face_ticks()
    assert abs(f.back - true["back"]) < TOL["rig_face_tick"]
    assert abs(f.front - true["front"]) < TOL["rig_face_tick"]
    frames = select_frames(f, live_pass.rig["ccds"])
    assert frames == {"A1": round(true["front"]), "A2": round(true["front"]), "B1": round(true["back"]),
                      "B2": round(true["back"])}


def test_sub_pitch_offset_recovered_and_nearest_frame_selected():
    rig = default_rig()
    rig.model.start_offset_mm = -0.28  # faces cross 0.7 tick after a pulse
    src = LiveSource.calibration_pass(rig, seed=4)
    f = find_faces(src.xray_lines(), *src.xray_references())
    true = rig.face_ticks()
    assert abs(f.back - true["back"]) < TOL["rig_face_tick"]
    assert abs(f.front - true["front"]) < TOL["rig_face_tick"]
    sel = select_frames(f, src.rig["ccds"])
    assert sel["B1"] == int(np.floor(true["back"] + 0.5)) and sel["A1"] == int(np.floor(true["front"] + 0.5))


def test_no_model_and_truncated_pass_are_clear_errors(live_xray):
    lines, dark, bright = live_xray
    with pytest.raises(FaceDetectionError, match="not found"):
        find_faces(np.tile(bright, (30, 1)), dark, bright)
    with pytest.raises(FaceDetectionError, match="back face is already in the beam"):
        find_faces(lines[20:], dark, bright)
    with pytest.raises(FaceDetectionError, match="front face is still in the beam"):
        find_faces(lines[:40], dark, bright)


def test_pin_shadows_match_true_projection(live_pass, live_xray):
    f = find_faces(*live_xray)
    pins = live_pass.scene.pins
    sh = find_pin_shadows(*live_xray, f, len(pins))
    true = np.sort(live_pass.twin.rig.xray.camera().project(pins[:, :2]))
    assert np.abs(sh.u - true).max() < TOL["rig_pin_shadow_px"]
    assert np.all(sh.u_std < TOL["rig_pin_shadow_px"])
    assert sh.n_lines > 20


def test_lost_pin_shadow_is_named():
    src = LiveSource.calibration_pass(None, seed=0)
    src.scene.pins = src.scene.pins[1:]  # a pin fell out of the model; the design still lists it
    lines = src.xray_lines()
    dark, bright = src.xray_references()
    f = find_faces(lines, dark, bright)
    with pytest.raises(PinShadowError, match="found 14 pin shadows.*15 pins.*lost"):
        find_pin_shadows(lines, dark, bright, f, 15)


def _check_registration(m, cam, face):
    act = face[m.ids[:, 1], m.ids[:, 0], :2]
    proj = cam.project(np.column_stack([act, np.zeros(len(act))]))
    err = np.hypot(*(proj - m.pixels).T)
    assert np.sum(err >= TOL["rig_registration_px"]) <= 1  # at most the smudged dot (an outlier, rejected later)
    return err


@pytest.mark.parametrize("name", ["A1", "B2"])
def test_dots_matched_to_the_right_grid_positions(live_pass, name):
    rig = live_pass.twin.rig
    tick = round(rig.face_ticks()["front" if name[0] == "A" else "back"])
    img = live_pass.ccd_frame(name, tick)
    m = match_grid(detect_dots(img), live_pass.calibration_model, camera=name, tick=tick)
    face = live_pass.scene.dots_front if name[0] == "A" else live_pass.scene.dots_back
    err = _check_registration(m, rig.ccds[name].camera(), face)
    good = err[err < TOL["rig_registration_px"]]
    assert np.sqrt(np.mean(good ** 2)) < TOL["rig_dot_centroid_rms_px"] * 2
    assert len(m.pixels) > 80 and m.score >= 6 and m.score - m.runner_up >= 2
    # pins among the dots: matched to the right pin
    pp = rig.ccds[name].camera().project(np.column_stack([live_pass.scene.pins[m.pin_ids, :2],
                                                          np.zeros(len(m.pin_ids))]))
    assert np.hypot(*(pp - m.pin_pixels).T).max() < TOL["rig_registration_px"]


def test_matching_with_many_missing_dots_and_a_mirrored_image():
    rig = default_rig()
    rig.model.missing_fraction = 0.12
    rig.model.smudges = 0
    twin = RigTwin(rig, seed=7)
    block = twin.calibration_block()
    assert (block.dots_front[..., 2] == 0).sum() > 10
    tick = round(rig.face_ticks()["front"])
    img = twin.ccd_frame(block, "A2", tick)
    cam = rig.ccds["A2"].camera()
    m = match_grid(detect_dots(img), rig.model.nominal(), camera="A2", tick=tick)
    err = _check_registration(m, cam, block.dots_front)
    assert np.all(err < TOL["rig_registration_px"])
    assert np.all(block.dots_front[m.ids[:, 1], m.ids[:, 0], 2] > 0)  # never matched to a missing dot
    # the same image mirrored: the registration must still find the true dots (a different lattice symmetry)
    W = img.shape[1]
    mm = match_grid(detect_dots(np.ascontiguousarray(img[:, ::-1])), rig.model.nominal(), camera="A2", tick=tick)
    px = mm.pixels.copy()
    px[:, 0] = W - 1 - px[:, 0]
    act = block.dots_front[mm.ids[:, 1], mm.ids[:, 0], :2]
    proj = cam.project(np.column_stack([act, np.zeros(len(act))]))
    assert np.all(np.hypot(*(proj - px).T) < TOL["rig_registration_px"])
    assert mm.symmetry != m.symmetry


def test_too_few_dots_names_camera_and_frame():
    blank = np.full((480, 640), 128, np.uint8)
    with pytest.raises(DotMatchError, match=r"camera B1, frame \(tick\) 33: only 0 dot"):
        match_grid(detect_dots(blank), default_rig().model.nominal(), camera="B1", tick=33)


def test_partial_dots_at_the_border_are_dropped():
    img = np.full((100, 100), 200, np.uint8)
    import cv2

    cv2.circle(img, (50, 50), 8, 10, -1)
    cv2.circle(img, (3, 50), 8, 10, -1)  # cut by the border
    b = detect_dots(img)
    assert len(b.xy) == 1 and np.allclose(b.xy[0], [50, 50], atol=0.05)


def test_pin_shadow_standard_errors_match_monte_carlo_spread():
    """mrcal-style: the predicted standard error of each shadow agrees with the spread over noise draws."""
    twin = RigTwin(seed=11)
    block = twin.calibration_block()
    rig = twin.rig
    ft = rig.face_ticks()
    ticks = range(int(ft["back"]) - 3, int(ft["front"]) + 4)
    dark, bright = twin.xray_references()
    us, preds = [], []
    for _ in range(24):
        lines = np.stack([twin.xray_line(block, t) for t in ticks])
        f = find_faces(lines, dark, bright, first_tick=ticks.start)
        sh = find_pin_shadows(lines, dark, bright, f, len(block.pins))
        us.append(sh.u)
        preds.append(sh.u_std)
    spread = np.std(np.asarray(us), axis=0, ddof=1)
    pred = np.mean(np.asarray(preds), axis=0)
    ratio = np.median(spread / pred)
    assert TOL["rig_mc_ratio_low"] < ratio < TOL["rig_mc_ratio_high"]
