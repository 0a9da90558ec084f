"""Rotation invariance: exact under the 8 symmetries of the pixel grid (rot90, flips)."""

import numpy as np
from _texture_brodatz import brodatz, brodatz_tile  # noqa: F401  (fixtures)
from _texture_strategies import cases
from hypothesis import given, settings
from tolerances import TOL

from foodvision.texture import FEATURE_FAMILIES, FEATURE_NAMES, extract

TRANSFORMS = {
    "rot90": lambda a: np.rot90(a, 1),
    "rot180": lambda a: np.rot90(a, 2),
    "rot270": lambda a: np.rot90(a, 3),
    "fliplr": np.fliplr,
    "flipud": np.flipud,
    "transpose": lambda a: a.T,
    "antitranspose": lambda a: np.rot90(a, 2).T,
}
IDX = {n: i for i, n in enumerate(FEATURE_NAMES)}
EXACT = [IDX[n] for fam in ("lbp_var", "cs_glcm", "histogram") for n in FEATURE_FAMILIES[fam]]
GABOR = [IDX[n] for n in FEATURE_FAMILIES["gabor"]]
WAVELET = [IDX[n] for n in FEATURE_FAMILIES["wavelet"]]


def _t(f, a):
    return None if a is None else np.ascontiguousarray(f(a))


@settings(max_examples=40, deadline=None)
@given(cases)
def test_dihedral_invariance(case):
    img, mask = case
    base = extract(img, mask)
    for name, f in TRANSFORMS.items():
        got = extract(_t(f, img), _t(f, mask))
        # integer counting families: bit-for-bit identical
        np.testing.assert_array_equal(got[EXACT], base[EXACT], err_msg=name)
        np.testing.assert_allclose(got[GABOR], base[GABOR], rtol=TOL["texture_gabor_dihedral_rtol"],
                                   atol=TOL["texture_gabor_dihedral_atol"], err_msg=name)
        # the wavelet energies may change by up to 10 %; the grid-averaged Haar energies are exactly
        # invariant (up to float64 summation order), which is what we check
        np.testing.assert_allclose(got[WAVELET], base[WAVELET], rtol=TOL["texture_reference_rtol"],
                                   atol=TOL["texture_reference_atol"], err_msg=name)


@settings(max_examples=20, deadline=None)
@given(cases)
def test_translation_inside_a_larger_background(case):
    """Padding the fragment with background (the caller's crop) does not change any feature."""
    img, mask = case
    m = np.ones(img.shape, bool) if mask is None else mask
    big = np.zeros((img.shape[0] + 9, img.shape[1] + 4), np.uint8)
    bigm = np.zeros(big.shape, bool)
    big[5:5 + img.shape[0], 1:1 + img.shape[1]] = img
    bigm[5:5 + img.shape[0], 1:1 + img.shape[1]] = m
    a, b = extract(img, m), extract(big, bigm)
    ints = EXACT
    np.testing.assert_array_equal(b[ints], a[ints])
    np.testing.assert_allclose(b[GABOR], a[GABOR], rtol=TOL["texture_gabor_dihedral_rtol"],
                               atol=TOL["texture_gabor_dihedral_atol"])
    np.testing.assert_allclose(b[WAVELET], a[WAVELET], rtol=TOL["texture_reference_rtol"],
                               atol=TOL["texture_reference_atol"])


def test_rot90_of_a_real_texture_tile(brodatz_tile):
    img = brodatz_tile
    base = extract(img)
    for name, f in TRANSFORMS.items():
        got = extract(_t(f, img))
        np.testing.assert_array_equal(got[EXACT], base[EXACT], err_msg=name)
        np.testing.assert_allclose(got[GABOR + WAVELET], base[GABOR + WAVELET],
                                   rtol=TOL["texture_gabor_dihedral_rtol"], err_msg=name)
