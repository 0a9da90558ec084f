"""Agreement with an independent straightforward implementation (tests/texture/_texture_reference.py)."""

import _texture_reference as ref
import numpy as np
import pywt
from _texture_strategies import cases
from hypothesis import given, settings
from tolerances import TOL

from foodvision.texture import FEATURE_FAMILIES, FEATURE_NAMES, extract
from foodvision.texture.glcm import cs_glcm
from foodvision.texture.lbp import riu2_labels

IDX = {n: i for i, n in enumerate(FEATURE_NAMES)}


def _sl(family):
    names = FEATURE_FAMILIES[family]
    return slice(IDX[names[0]], IDX[names[-1]] + 1)


def _full(mask, img):
    return np.ones(img.shape, dtype=bool) if mask is None else mask


@settings(max_examples=25, deadline=None)
@given(cases)
def test_lbp_var_exact(case):
    img, mask = case
    hist, cent = ref.lbp_var(img, _full(mask, img))
    got = extract(img, mask)
    np.testing.assert_array_equal(got[_sl("lbp_var")][:10], hist)
    np.testing.assert_array_equal(got[_sl("lbp_var")][10:], cent)


@settings(max_examples=25, deadline=None)
@given(cases)
def test_cs_glcm_matrix_exact_and_features(case):
    img, mask = case
    m = _full(mask, img)
    for r in (1, 2):
        np.testing.assert_array_equal(cs_glcm(img, mask, r=r), ref.glcm_matrix(img, m, r))
    want = np.concatenate([ref.glcm_props(img, m, 1), ref.glcm_props(img, m, 2)])
    np.testing.assert_allclose(extract(img, mask, features="cs_glcm"), want,
                               rtol=TOL["texture_reference_rtol"], atol=TOL["texture_reference_atol"])


@settings(max_examples=25, deadline=None)
@given(cases)
def test_histogram_and_wavelet(case):
    img, mask = case
    m = _full(mask, img)
    got = extract(img, mask, features=["histogram", "wavelet"])
    np.testing.assert_allclose(got[:13], ref.histogram(img, m),
                               rtol=TOL["texture_reference_rtol"], atol=TOL["texture_reference_atol"])
    np.testing.assert_allclose(got[13:], ref.wavelet(img, m),
                               rtol=TOL["texture_reference_rtol"], atol=TOL["texture_reference_atol"])


@settings(max_examples=15, deadline=None)
@given(cases)
def test_gabor(case):
    img, mask = case
    got = extract(img, mask, features="gabor")
    want = ref.gabor(img, _full(mask, img))
    scale = np.max(np.abs(want))   # float32 FFT: error relative to the response's scale
    np.testing.assert_allclose(got, want, rtol=TOL["texture_gabor_reference_rtol"],
                               atol=TOL["texture_gabor_reference_rtol"] * scale)


@settings(max_examples=25, deadline=None)
@given(cases)
def test_wavelet_energies_are_fractions_of_the_variance(case):
    """Parseval: the four grid-averaged energies add up to sum((x - mean)^2) over the foreground."""
    img, mask = case
    p = extract(img, mask, features="wavelet")
    m = _full(mask, img)
    if np.ptp(img[m]) == 0:
        np.testing.assert_array_equal(p, 0.0)
    else:
        assert abs(p.sum() - 1.0) < TOL["texture_wavelet_sum_atol"]
        assert np.all(p >= 0)


def test_wavelet_matches_pywt_swt2_on_a_periodic_tile():
    """The grid-averaged energies equal those of pywt's stationary (undecimated) Haar transform
    (norm=True) of the mean-subtracted tile on a zero background wide enough that nothing wraps."""
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (24, 24), dtype=np.uint8)
    x = np.pad(img - img.mean(), 12)                   # 48 x 48, zero background, no wrap effects
    coeffs = pywt.swt2(x, "haar", level=3, trim_approx=True, norm=True)
    # norm=True: each level is a tight frame of bound 1 (coefficients / 2 per level in 2-D)
    e = np.array([np.sum(coeffs[0] ** 2)] + [sum(np.sum(d ** 2) for d in coeffs[k]) for k in (3, 2, 1)])
    np.testing.assert_allclose(extract(img, features="wavelet"), e / e.sum(), rtol=TOL["texture_reference_rtol"])


def test_riu2_labels_map_matches_features():
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (30, 25), dtype=np.uint8)
    lab = riu2_labels(img)
    hist = np.bincount(lab[lab >= 0], minlength=10) / np.sum(lab >= 0)
    np.testing.assert_array_equal(hist, extract(img, features=[f"lbp_{k}" for k in range(10)]))


def test_skimage_lbp_differs_only_by_the_circle():
    """skimage's local_binary_pattern(P=8, R=1, 'uniform') samples a circle and interpolates
    the diagonals; on an image that is constant along one axis the diagonal samples equal
    pixel values' interpolation between equal pixels, so both definitions agree exactly."""
    from skimage.feature import local_binary_pattern

    rng = np.random.default_rng(6)
    row = rng.integers(0, 256, 40)
    img = np.tile(row, (30, 1)).astype(np.uint8)         # constant down the columns
    ours = riu2_labels(img)
    sk = local_binary_pattern(img, 8, 1, method="uniform").astype(int)
    inner = ours >= 0
    np.testing.assert_array_equal(ours[inner], sk[inner])
    # on a random image they differ on a sizeable fraction of pixels (docs/texture.md)
    img2 = rng.integers(0, 256, (40, 40), dtype=np.uint8)
    a, b = riu2_labels(img2), local_binary_pattern(img2, 8, 1, method="uniform").astype(int)
    assert np.mean(a[a >= 0] != b[a >= 0]) > 0.05
