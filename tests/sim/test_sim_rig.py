"""The rig description, the twin's geometry and its renderers."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.io.sources import flat_field
from foodvision.sim import _kernels
from foodvision.sim.ccd_render import stripe_image
from foodvision.sim.rig import RigDescription, default_rig, load_rig_description
from foodvision.sim.scene import EmptyBelt
from foodvision.sim.twin import RigTwin

TSAI_KEYS = {"f", "kappa1", "R", "T", "cx", "cy", "sx", "ncx", "nfx", "dx", "dy"}
LINESCAN_KEYS = {"f", "u0", "theta", "tx", "ty", "H", "source_xy", "pixel_mm"}


def test_rig_description_round_trip(tmp_path):
    rig = default_rig()
    path = rig.save(tmp_path / "rig.json")
    again = load_rig_description(path)
    assert again.to_dict() == rig.to_dict()
    with pytest.raises(FileExistsError):
        rig.save(tmp_path / "rig.json")


def test_rig_description_bad_keys_named():
    d = default_rig().to_dict()
    d["ccds"]["A1"]["focal"] = 3.0
    with pytest.raises(ValueError, match="ccds.A1.*focal"):
        RigDescription.from_dict(d)
    d = default_rig().to_dict()
    del d["ccds"]["B2"]
    with pytest.raises(ValueError, match="B2"):
        RigDescription.from_dict(d)
    d = default_rig().to_dict()
    d["format_version"] = 99
    with pytest.raises(ValueError, match="format_version"):
        RigDescription.from_dict(d)


def test_truth_has_the_rig_json_schema():
    t = default_rig().truth()
    assert set(t["ccd"]) == {"A1", "A2", "B1", "B2"}
    for c in t["ccd"].values():
        assert TSAI_KEYS <= set(c)
    assert LINESCAN_KEYS <= set(t["xray"])
    json.dumps(t)


def test_public_description_has_no_truth():
    pub = default_rig().public()
    text = json.dumps(pub)
    for key in ('"f"', '"kappa1"', '"R"', '"T"', '"theta"'):
        assert key not in text


@settings(max_examples=40, deadline=None)
@given(u=st.floats(0, 1279), t=st.floats(100, 900))
def test_xray_rays_project_back_to_their_pixel(u, t):
    x = default_rig().xray
    d = x.ray_directions(np.array([u]))[0]
    p = x.source_xy() + t * d
    assert abs(x.camera().project(p[None])[0] - u) < 1e-6
    assert abs(x.project(p[None])[0] - u) < 1e-6


@settings(max_examples=40, deadline=None)
@given(off=st.floats(-0.99, 0.99), ang=st.floats(-1.2, 1.2))
def test_circle_chord_is_analytic(off, ang):
    r = 1.5
    c = np.array([10.0, -30.0])
    d = np.array([math.sin(ang), math.cos(ang)])
    n = np.array([d[1], -d[0]])
    src = c + off * r * n - 500 * d
    L = _kernels.circle_chords(src, d[None], c[None], np.array([r]))[0]
    assert abs(L - 2 * r * math.sqrt(1 - off ** 2)) < TOL["rig_exact"] * 1e3


def test_rect_chord_vertical_and_oblique():
    src = np.array([0.0, -700.0])
    dirs = np.array([[0.0, 1.0], [0.6, 0.8]])
    L = _kernels.rect_chords(src, dirs, -150.0, 150.0, -60.0, 0.0)
    assert abs(L[0] - 60.0) < TOL["rig_exact"]
    # oblique ray: enters y = -60 at x = 480 (outside), so it misses the block
    assert L[1] == 0.0


def test_empty_belt_flat_fields_to_one():
    twin = RigTwin(seed=1)
    dark, bright = twin.xray_references()
    line = twin.xray_line(EmptyBelt(), 0)
    T = flat_field(line, dark, bright)
    assert abs(float(np.median(T)) - 1.0) < TOL["rig_flat_field"] / 5
    assert np.abs(T - 1).max() < TOL["rig_flat_field"]


class _Box:
    """A 20 mm tall box on the belt, X in [-40, 40], all Z."""

    def xray_path_lengths(self, z, source_xy, directions):
        return {}

    def surface_height(self, x, z):
        x = np.asarray(x, float)
        return np.where(np.abs(x) <= 40.0, 20.0, 0.0) + 0 * np.asarray(z, float)


def test_stripe_on_height_field_back_projects_to_its_height():
    from foodvision.rig.coplanarity import laser_points, stripe_peaks

    rig = default_rig()
    twin = RigTwin(rig, seed=0)
    ccd = rig.ccds["A2"]
    img = twin.ccd_frame(_Box(), "A2", 0)
    pk = stripe_peaks(img, min_contrast=20.0)
    assert len(pk) > 200
    P, dt = laser_points(ccd.camera(), pk, None)
    on_box = np.abs(P[:, 0]) < 38
    on_belt = np.abs(P[:, 0]) > 45
    assert on_box.sum() > 50 and on_belt.sum() > 50
    assert np.median(np.abs(-P[on_box, 1] - 20.0)) < TOL["rig_stripe_height_mm"]
    assert np.median(np.abs(P[on_belt, 1])) < TOL["rig_stripe_height_mm"]
    assert np.allclose(dt, 0.0)


def test_stripe_occlusion_hides_the_far_foot_of_a_step():
    """An upstream camera cannot see the belt just behind a tall wall that rises toward it."""

    class Wall:
        def xray_path_lengths(self, z, s, d):
            return {}

        def surface_height(self, x, z):
            z = np.asarray(z, float)
            return np.where((z > -30.0) & (z < -2.0), 40.0, 0.0) + 0 * np.asarray(x, float)

    rig = default_rig()
    img_wall = stripe_image(Wall(), rig.ccds["A1"], 0, 0.4, rig.laser, np.random.default_rng(0))
    img_free = stripe_image(EmptyBelt(), rig.ccds["A1"], 0, 0.4, rig.laser, np.random.default_rng(0))
    assert img_free.max() > 50
    assert img_wall.max() < 0.2 * img_free.max()
