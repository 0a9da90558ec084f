"""The public contract: names, order, subsets, batches and bad input."""

import numpy as np
import pytest
from _texture_strategies import make_case
from tolerances import TOL

import foodvision.texture as tex
from foodvision.texture import FEATURE_FAMILIES, FEATURE_NAMES, extract, extract_batch


def test_names_and_families():
    assert len(FEATURE_NAMES) == 56
    assert FEATURE_NAMES[:3] == ("lbp_0", "lbp_1", "lbp_2") and FEATURE_NAMES[9] == "lbp_9"
    assert FEATURE_NAMES[10] == "var_c01" and FEATURE_NAMES[20] == "var_c11"
    assert FEATURE_NAMES[21:29] == ("gabor_mean_f4", "gabor_std_f4", "gabor_mean_f8", "gabor_std_f8",
                                    "gabor_mean_f16", "gabor_std_f16", "gabor_mean_f32", "gabor_std_f32")
    assert FEATURE_NAMES[29:33] == ("wavelet_L3", "wavelet_H1", "wavelet_H2", "wavelet_H3")
    assert FEATURE_NAMES[33:38] == tuple(f"glcm_{p}_r1" for p in
                                         ("entropy", "energy", "contrast", "homogeneity", "correlation"))
    assert FEATURE_NAMES[43:50] == tuple(f"hist_bin_{k}" for k in range(1, 8))
    assert FEATURE_NAMES[50:] == ("hist_mean", "hist_variance", "hist_entropy", "hist_energy",
                                  "hist_skewness", "hist_kurtosis")
    assert list(FEATURE_FAMILIES) == ["lbp_var", "gabor", "wavelet", "cs_glcm", "histogram"]
    assert sum(FEATURE_FAMILIES.values(), ()) == FEATURE_NAMES
    assert set(tex.__all__) >= {"extract", "extract_batch", "FEATURE_NAMES", "FEATURE_FAMILIES"}


def test_subset_equals_the_full_vector_in_the_callers_order():
    img, mask = make_case(50, 44, 1, "blob", 1.0)
    full = extract(img, mask)
    rng = np.random.default_rng(0)
    for _ in range(10):
        names = list(rng.choice(FEATURE_NAMES, size=rng.integers(1, 12), replace=False))
        got = extract(img, mask, features=names)
        want = full[[FEATURE_NAMES.index(n) for n in names]]
        gab = np.array([n.startswith("gabor") for n in names])
        np.testing.assert_array_equal(got[~gab], want[~gab])
        # a Gabor subset may use a smaller FFT grid: same values up to float32 rounding
        np.testing.assert_allclose(got[gab], want[gab], rtol=TOL["texture_gabor_dihedral_rtol"],
                                   atol=TOL["texture_gabor_dihedral_atol"])
    np.testing.assert_array_equal(extract(img, mask, features=["gabor"]), full[21:29])


def test_lbp_histogram_sums_to_one_and_var_is_sorted():
    img, mask = make_case(40, 40, 2, "ellipse", 0.7)
    v = extract(img, mask)
    assert abs(v[:10].sum() - 1) < TOL["texture_wavelet_sum_atol"]
    assert np.all(np.diff(v[10:21]) >= 0)
    assert abs(v[43:50].sum() - 1) < TOL["texture_wavelet_sum_atol"]


def test_constant_fragment_has_defined_features():
    img = np.full((20, 20), 77, np.uint8)
    v = extract(img)
    assert np.all(np.isfinite(v))
    assert v[FEATURE_NAMES.index("lbp_8")] == 1.0          # all neighbours >= centre
    assert np.all(v[10:21] == 0) and np.all(v[21:33] == 0)
    assert v[FEATURE_NAMES.index("glcm_correlation_r1")] == 1.0


def test_batch_equals_loop_and_threads():
    cases = [make_case(h, w, s, k, 1.0) for s, (h, w, k) in
             enumerate([(30, 40, "ellipse"), (25, 25, "blob"), (60, 33, "none"), (41, 52, "blob")] * 3)]
    imgs = [c[0] for c in cases]
    masks = [c[1] for c in cases]
    loop = np.array([extract(i, m) for i, m in zip(imgs, masks)])
    np.testing.assert_array_equal(extract_batch(imgs, masks), loop)
    np.testing.assert_array_equal(extract_batch(imgs, masks, n_jobs=2), loop)
    np.testing.assert_array_equal(extract_batch(imgs, masks, features=["lbp_9", "hist_mean"], n_jobs=-1),
                                  loop[:, [9, 50]])
    ticks = []
    extract_batch(imgs, masks, progress=lambda done, total: ticks.append(1))
    assert sum(ticks) == len(imgs)


def test_batch_keeps_going_past_a_bad_fragment():
    good, gm = make_case(30, 30, 3, "ellipse", 1.0)
    imgs = [good, good.astype(np.float32), good]
    masks = [gm, gm, np.zeros_like(gm)]
    with pytest.raises(TypeError, match=r"images\[1\]"):
        extract_batch(imgs, masks)
    out = extract_batch(imgs, masks, errors="nan")
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all() and np.isnan(out[2]).all()


@pytest.mark.parametrize("image, mask, exc, match", [
    (np.zeros((10, 10, 3), np.uint8), None, ValueError, "2-D"),
    (np.zeros((10, 10), np.float64), None, TypeError, "img_as_ubyte"),
    (np.zeros((10, 10), np.uint8), np.ones((10, 9), bool), ValueError, "shape"),
    (np.zeros((10, 10), np.uint8), np.ones((10, 10), np.uint8), TypeError, "mask > 0"),
    (np.zeros((10, 10), np.uint8), np.zeros((10, 10), bool), ValueError, "no foreground"),
    (np.zeros((10, 10), np.uint8), np.eye(10, dtype=bool), ValueError, "no interior pixel"),
    (np.zeros((2, 10), np.uint8), None, ValueError, "3 x 3"),
])
def test_bad_input_is_a_clear_error(image, mask, exc, match):
    with pytest.raises(exc, match=match):
        extract(image, mask)


@pytest.mark.parametrize("features, match", [(["lbp_10"], "unknown feature"), ([], "empty"),
                                             (["lbp_0", "lbp_0"], "more than once"), (3, "sequence")])
def test_bad_feature_names(features, match):
    with pytest.raises((ValueError, TypeError), match=match):
        extract(np.zeros((8, 8), np.uint8), features=features)


def test_bad_batch_arguments():
    img = np.zeros((8, 8), np.uint8)
    with pytest.raises(ValueError, match="one entry per image"):
        extract_batch([img, img], [None])
    with pytest.raises(ValueError, match="n_jobs"):
        extract_batch([img], n_jobs=0)
    with pytest.raises(ValueError, match="errors"):
        extract_batch([img], errors="ignore")
    with pytest.raises(ValueError, match="sequence of 2-D images"):
        extract_batch(img)


def test_family_functions_are_the_slices_of_extract():
    from foodvision.texture.gabor import GABOR_FREQUENCIES, gabor_features, gabor_magnitude
    from foodvision.texture.glcm import cs_glcm_features
    from foodvision.texture.histogram import histogram_features
    from foodvision.texture.lbp import lbp_var_features
    from foodvision.texture.wavelet import wavelet_features

    img, mask = make_case(45, 38, 8, "blob", 1.5)
    full = extract(img, mask)
    for fn, fam in [(lbp_var_features, "lbp_var"), (gabor_features, "gabor"), (wavelet_features, "wavelet"),
                    (cs_glcm_features, "cs_glcm"), (histogram_features, "histogram")]:
        idx = [FEATURE_NAMES.index(n) for n in FEATURE_FAMILIES[fam]]
        np.testing.assert_array_equal(fn(img, mask), full[idx])
    # the display helper gives the same |G| statistics (float64 vs float32 DFT)
    mag = gabor_magnitude(img, mask, GABOR_FREQUENCIES[1])[mask]
    np.testing.assert_allclose([mag.mean(), mag.std()], full[[23, 24]], rtol=TOL["texture_gabor_reference_rtol"])


def test_gabor_grids_never_wrap_into_the_fragment():
    """Every frequency gets a DFT grid of at least (h + R, w + R) (so the circular convolution is
    the linear one on the fragment), with even sizes (the half-stored filter spectra need them),
    and every requested frequency exactly once."""
    from foodvision.texture._gabor_fft import RADII, grids

    rng = np.random.default_rng(7)
    for _ in range(200):
        h, w = (int(v) for v in rng.integers(3, 400, 2))
        which = tuple(sorted(rng.choice(4, size=int(rng.integers(1, 5)), replace=False).tolist()))
        plan = grids(h, w, which)
        assert sorted(i for _, idx in plan for i in idx) == list(which)
        for (p, q), idx in plan:
            assert p % 2 == 0 and q % 2 == 0
            r = max(RADII[i] for i in idx)
            assert p >= h + r and q >= w + r


def test_feature_plan_cache_keeps_errors_and_results():
    """The resolved-feature cache must neither swallow a bad request nor change a good one."""
    img = np.random.default_rng(3).integers(0, 256, (40, 40), dtype=np.uint8)
    for _ in range(2):  # a bad request raises every time, not only the first
        with pytest.raises(ValueError, match="not_a_feature"):
            extract(img, features=["lbp_0", "not_a_feature"])
    subset = ["hist_mean", "lbp_3", "gabor_std_f8"]
    first, second = extract(img, features=subset), extract(img, features=list(subset))
    np.testing.assert_array_equal(first, second)
    want = extract(img)[[FEATURE_NAMES.index(n) for n in subset]]
    np.testing.assert_array_equal(first[:2], want[:2])
    # the lone Gabor frequency may get a smaller FFT grid: equal up to float32 rounding
    np.testing.assert_allclose(first[2], want[2], rtol=TOL["texture_gabor_dihedral_rtol"],
                               atol=TOL["texture_gabor_dihedral_atol"])
