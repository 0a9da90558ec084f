"""The fillet pass renders the stripe with the rig's laser sheet, as the calibration pass and the live twin do."""

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner
from tolerances import TOL

from foodvision.rig.coplanarity import laser_points
from foodvision.sim.poultry import make_layout, render_stripe_rows
from foodvision.sim.rig import LaserSpec, default_rig

SHEET = {"offset_mm": 1.5, "tilt_x": 3e-3, "tilt_y": -2e-3}


@pytest.fixture(scope="module")
def layout():
    rig = default_rig()
    return make_layout(np.random.default_rng(4), 1, belt_x_range=tuple(rig.belt_x_range), product_mix="simple")


def _height_error(lay, rig, rows_by_cam, k0, plane, every=10):
    """Back-project rendered stripe rows on meat through the true camera onto ``plane``; |height - surface|."""
    errs = []
    for name, d in rows_by_cam.items():
        cam = rig.ccds[name].camera()
        for i in range(0, d["row"].shape[0], every):
            c = np.nonzero(np.isfinite(d["row"][i]) & d["on_meat"][i])[0]
            if c.size == 0:
                continue
            P, _ = laser_points(cam, np.column_stack([c.astype(float), d["row"][i][c]]), plane, rig.pitch_mm)
            h = lay.surface_height(P[:, 0], P[:, 2] - (k0 + i) * rig.pitch_mm)
            errs.append(np.abs(h + P[:, 1]))
    return np.concatenate(errs)


@pytest.mark.parametrize("sheet", [{"offset_mm": 0.0, "tilt_x": 0.0, "tilt_y": 0.0}, SHEET,
                                   {"offset_mm": -1.0, "tilt_x": -2e-3, "tilt_y": 4e-3}])
def test_rendered_stripe_lies_where_the_sheet_meets_the_surface(layout, sheet):
    """Law: a rendered stripe pixel, back-projected onto the TRUE sheet, lands on the fillet's surface."""
    rig = dataclasses.replace(default_rig(), laser=LaserSpec(**sheet))
    k0, k1 = layout.tick_range(layout.fillets[0])
    rows = render_stripe_rows(layout, rig, k0, k1)
    e = _height_error(layout, rig, rows, k0, sheet)
    assert e.size > 10000
    assert np.median(e) < TOL["xray_sheet_render_median_mm"]
    assert np.quantile(e, 0.95) < TOL["xray_sheet_render_p95_mm"]
    if sheet["offset_mm"]:
        # and the beam plane is not where it was rendered: the same pixels miss the surface there
        e0 = _height_error(layout, rig, rows, k0, {"offset_mm": 0.0, "tilt_x": 0.0, "tilt_y": 0.0})
        assert np.quantile(e0, 0.95) > 10 * TOL["xray_sheet_render_p95_mm"]


def test_default_rig_sheet_is_the_beam_plane_and_renders_as_before(layout):
    """The default twin is coplanar; an explicitly aligned LaserSpec renders the same rows bit for bit."""
    rig = default_rig()
    assert (rig.laser.offset_mm, rig.laser.tilt_x, rig.laser.tilt_y) == (0.0, 0.0, 0.0)
    k0, _ = layout.tick_range(layout.fillets[0])
    a = render_stripe_rows(layout, rig, k0 + 40, k0 + 60)
    b = render_stripe_rows(layout, dataclasses.replace(rig, laser=LaserSpec(sigma_mm=0.25)), k0 + 40, k0 + 60)
    c = render_stripe_rows(layout, dataclasses.replace(rig, laser=LaserSpec(**SHEET)), k0 + 40, k0 + 60)
    for n in a:
        np.testing.assert_array_equal(a[n]["row"], b[n]["row"])
        assert np.nanmax(np.abs(a[n]["row"] - c[n]["row"])) > 1.0  # the misaligned sheet moves the stripe


def test_live_full_frames_and_profile_renderer_agree_on_a_misaligned_sheet(layout):
    """The twin's full-frame renderer (calibration pass, live source) and the fillet pass's profile renderer
    put the stripe of a misaligned sheet on the same rows."""
    from foodvision.sim.twin import RigTwin
    from foodvision.xray.stripe import detect_stripe

    rig = dataclasses.replace(default_rig(), laser=LaserSpec(**SHEET))
    twin = RigTwin(rig, seed=2)
    k0, k1 = layout.tick_range(layout.fillets[0])
    ticks = [(k0 + k1) // 2, (k0 + k1) // 2 + 25]
    diffs, moved = [], []
    aligned = default_rig()
    for t in ticks:
        prof = render_stripe_rows(layout, rig, t, t + 1)
        prof0 = render_stripe_rows(layout, aligned, t, t + 1)
        for name in ("A1", "B2"):
            rows, _ = detect_stripe(twin.ccd_frame(layout, name, t), method="cog", min_peak=20.0, background=6.0)
            ok = np.isfinite(rows) & np.isfinite(prof[name]["row"][0]) & prof[name]["on_meat"][0]
            diffs.append(np.abs(rows[ok] - prof[name]["row"][0][ok]))
            ok0 = ok & np.isfinite(prof0[name]["row"][0])
            moved.append(np.abs(rows[ok0] - prof0[name]["row"][0][ok0]))
    d = np.concatenate(diffs)
    assert d.size > 300
    assert np.median(d) < TOL["xray_sheet_live_vs_profile_px"]
    # not trivially close: against the beam-plane rendering the live stripe is several pixels away
    assert np.median(np.concatenate(moved)) > 4 * TOL["xray_sheet_live_vs_profile_px"]


def test_simulate_laser_sheet_option(tmp_path):
    from foodvision.rig.cli import simulate

    bad = CliRunner().invoke(simulate, ["--out", str(tmp_path / "x"), "--laser-sheet", "1", "3", "0"])
    assert bad.exit_code != 0 and "radians" in bad.output
    assert not (tmp_path / "x").exists()
    res = CliRunner().invoke(simulate, ["--out", str(tmp_path / "rec"), "--laser-sheet", "1.5", "0.003", "-0.002",
                                        "--write-rig-description", str(tmp_path / "rig.json"), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads((tmp_path / "rig.json").read_text())
    assert d["laser"]["offset_mm"] == 1.5 and d["laser"]["tilt_x"] == 0.003 and d["laser"]["tilt_y"] == -0.002
    truth = json.loads((tmp_path / "rec" / "truth.json").read_text())
    assert truth["laser"] == d["laser"]
