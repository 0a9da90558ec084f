"""The physical fragment generator (foodvision.sim.walnut)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.sim.walnut import (
    DEFAULT_CAMERA,
    DEFAULT_COUNTS,
    LABEL_OF_SUBTYPE,
    SUBTYPES,
    CameraModel,
    GeneratorConfig,
    expose,
    fragment_transmittance,
    generate_fragments,
    render_fragment,
)


def test_constants_match_table_5_1():
    assert SUBTYPES == ("light_meat", "dark_meat", "shell_inner", "shell_outer")
    assert DEFAULT_COUNTS == {"light_meat": 213, "dark_meat": 217, "shell_inner": 212, "shell_outer": 209}
    assert sum(v for k, v in DEFAULT_COUNTS.items() if LABEL_OF_SUBTYPE[k] == "meat") == 430
    assert sum(v for k, v in DEFAULT_COUNTS.items() if LABEL_OF_SUBTYPE[k] == "shell") == 421


@pytest.mark.parametrize("subtype", SUBTYPES)
def test_render_types_and_determinism(subtype):
    img, mask = render_fragment(np.random.default_rng(3), subtype, size_mm=12)
    img2, mask2 = render_fragment(np.random.default_rng(3), subtype, size_mm=12)
    assert img.dtype == np.uint8 and mask.dtype == bool and img.shape == mask.shape
    assert np.array_equal(img, img2) and np.array_equal(mask, mask2)
    # the fragment is darker than the film around it, everywhere on average
    assert img[mask].mean() < img[~mask].mean()
    # the film is bare at the border
    assert not mask[0].any() and not mask[-1].any() and not mask[:, 0].any() and not mask[:, -1].any()


@settings(max_examples=25, deadline=None)
@given(size=st.floats(3.0, 25.0), seed=st.integers(0, 2**31), sub=st.sampled_from(SUBTYPES))
def test_size_is_equal_area_diameter(size, seed, sub):
    app, mask = fragment_transmittance(np.random.default_rng(seed), sub, size_mm=size)
    d_mm = 2 * math.sqrt(mask.sum() / math.pi) * 0.2
    assert abs(d_mm - size) / size < TOL["walnut.size_rel"]
    assert np.all(app[~mask] == 1.0) and np.all((app >= 0) & (app <= 1))


def test_default_size_range():
    rng = np.random.default_rng(0)
    sizes = [fragment_transmittance(rng, "light_meat", return_info=True)[2]["size_mm"] for _ in range(40)]
    assert 5.0 <= min(sizes) and max(sizes) <= 25.0


def _sample_means(sub, n=40, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        app, mask = fragment_transmittance(rng, sub, size_mm=15)
        out.append(app[mask].mean())
    return np.array(out)


def test_brightness_physics_5_2_and_5_5_3():
    m = {s: _sample_means(s) for s in SUBTYPES}
    # light meat is translucent and the brightest
    assert np.median(m["light_meat"]) > max(np.median(m[s]) for s in SUBTYPES if s != "light_meat")
    # reflected light makes inner-up shells lighter than outer-up shells
    assert np.median(m["shell_inner"]) > np.median(m["shell_outer"])
    # dark meat is about as dark as shell (5.5.3): its brightness range overlaps the
    # outer-up shells', and its median lies inside the range of the shells
    lo, hi = np.percentile(m["dark_meat"], [10, 90])
    slo, shi = np.percentile(m["shell_outer"], [10, 90])
    assert lo < shi and slo < hi
    shells = np.r_[m["shell_inner"], m["shell_outer"]]
    assert np.percentile(shells, 10) < np.median(m["dark_meat"]) < np.percentile(shells, 90)


def _fold_band_fraction(app, mask, period_px):
    """Fraction of the interior's log-appearance variance in the band of the fold period."""
    import cv2
    inner = cv2.erode(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    x = np.log(app)
    x = np.where(inner, x - x[inner].mean(), 0.0)
    P = np.abs(np.fft.fft2(x)) ** 2
    fy, fx = np.meshgrid(np.fft.fftfreq(x.shape[0]), np.fft.fftfreq(x.shape[1]), indexing="ij")
    f = np.hypot(fx, fy)
    band = (f > 0.6 / period_px) & (f < 1.6 / period_px)
    return P[band].sum() / P[f > 0].sum()


def test_meat_has_fold_stripes_outer_shell_little_texture():
    rng = np.random.default_rng(1)
    fr = {s: [] for s in ("light_meat", "dark_meat", "shell_outer")}
    for s in fr:
        for _ in range(12):
            app, mask, info = fragment_transmittance(rng, s, size_mm=20, return_info=True)
            period = info.get("fold_period_px", 7.5)
            fr[s].append(_fold_band_fraction(app, mask, period))
    assert np.median(fr["light_meat"]) > 3 * np.median(fr["shell_outer"])
    assert np.median(fr["dark_meat"]) > 3 * np.median(fr["shell_outer"])


def test_difficulty_weakens_meat_stripes():
    a = fragment_transmittance(np.random.default_rng(2), "light_meat", 18, difficulty=0.0, return_info=True)[2]
    b = fragment_transmittance(np.random.default_rng(2), "light_meat", 18, difficulty=2.0, return_info=True)[2]
    assert b["fold_depth"] < a["fold_depth"]


def test_illumination_scales_the_film():
    app = np.ones((200, 200), np.float32)
    lo = expose(app, np.random.default_rng(0), background=100.0, illumination=1.0).astype(float).mean()
    hi = expose(app, np.random.default_rng(0), background=100.0, illumination=1.5).astype(float).mean()
    assert abs(hi / lo - 1.5) < 0.01


def test_photon_noise_law():
    cam = CameraModel(lens_sigma_px=0.0)
    img = expose(np.full((200, 200), 0.5, np.float32), np.random.default_rng(0), background=200.0, camera=cam)
    var = img.astype(float).var()
    expected = 100.0 / cam.full_well_dn + cam.read_noise_dn ** 2 + 1 / 12  # shot + read + rounding
    assert abs(var / expected - 1) < TOL["walnut.noise_var_rel"]
    assert abs(img.mean() - 100.0) < 0.1


def test_motion_blur_is_along_rows_only():
    app = np.ones((64, 64), np.float32)
    app[:, ::4] = 0.3   # vertical stripes: unchanged by blur along rows (axis 0)
    cam = CameraModel(lens_sigma_px=0.0, read_noise_dn=0.0, full_well_dn=1e6)
    a = expose(app, np.random.default_rng(0), background=200.0, camera=cam).astype(float)
    b = expose(app, np.random.default_rng(0), background=200.0, camera=cam, motion_blur_px=6.5).astype(float)
    assert np.abs(a - b).max() <= 1.0
    app2 = app.T.copy()   # horizontal stripes: smeared
    c = expose(app2, np.random.default_rng(0), background=200.0, camera=cam).astype(float)
    d = expose(app2, np.random.default_rng(0), background=200.0, camera=cam, motion_blur_px=6.5).astype(float)
    assert d.std() < 0.5 * c.std()


def test_generate_fragments_per_fragment_seeds():
    cfg = GeneratorConfig(counts={"light_meat": 3, "dark_meat": 2, "shell_inner": 0, "shell_outer": 1})
    a = list(generate_fragments(7, cfg))
    b = list(generate_fragments(7, cfg))
    assert [x[1] for x in a] == ["light_meat"] * 3 + ["dark_meat"] * 2 + ["shell_outer"]
    assert all(np.array_equal(p[2], q[2]) for p, q in zip(a, b))
    c = list(generate_fragments(8, cfg))
    assert not np.array_equal(a[0][2], c[0][2])


@pytest.mark.parametrize("kwargs, match", [
    ({"subtype": "walnut"}, "subtype"),
    ({"subtype": "dark_meat", "size_mm": -1}, "size_mm"),
    ({"subtype": "dark_meat", "mm_per_px": 0}, "mm_per_px"),
    ({"subtype": "dark_meat", "difficulty": -0.5}, "difficulty"),
    ({"subtype": "dark_meat", "illumination": 0}, "illumination"),
    ({"subtype": "dark_meat", "motion_blur_px": -2}, "motion_blur_px"),
])
def test_bad_parameters_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        render_fragment(np.random.default_rng(0), **kwargs)


def test_bad_rng_and_appearance():
    with pytest.raises(TypeError, match="rng"):
        render_fragment("seed", "dark_meat")
    with pytest.raises(ValueError, match="appearance"):
        expose(np.ones(5), np.random.default_rng(0))


def test_small_fragments_on_request():
    img, mask = render_fragment(np.random.default_rng(0), "shell_outer", size_mm=2.0)
    assert 0 < mask.sum() < 200 and img.shape[0] >= 16
    assert DEFAULT_CAMERA.background_dn < 255


# Appearance statistics of fixed-seed 12 mm fragments under GENERATOR_VERSION 1.1.
# Changing the generator's physics must bump GENERATOR_VERSION (datasets and the
# sorter's model cache record it) and update these numbers.
_REGRESSION_1_1 = {  # subtype: (pixels, mean, std)
    "light_meat": (2828, 0.537882, 0.046082),
    "dark_meat": (2828, 0.124154, 0.038610),
    "shell_inner": (2826, 0.316389, 0.031976),
    "shell_outer": (2826, 0.138185, 0.022072),
}


@pytest.mark.parametrize("subtype", SUBTYPES)
def test_regression_against_version_1_1(subtype):
    from foodvision.sim.walnut import GENERATOR_VERSION

    assert GENERATOR_VERSION == "1.1"
    app, mask = fragment_transmittance(np.random.default_rng(2024), subtype, size_mm=12.0)
    n, mean, std = _REGRESSION_1_1[subtype]
    assert int(mask.sum()) == n
    assert abs(app[mask].mean() - mean) < TOL["walnut.regression_abs"]
    assert abs(app[mask].std() - std) < TOL["walnut.regression_abs"]
