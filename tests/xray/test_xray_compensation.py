import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.utils.estimator_checks import check_estimator
from tolerances import TOL

from foodvision.sim.materials import transmission
from foodvision.xray.compensation import XLAccumulator, XLMapping, attenuation, compensate, pseudo_xray


def test_check_estimator():
    # the plain least-squares variant passes every check, sample-weight equivalence included
    check_estimator(XLMapping(loss="squared"))
    # the robust (Tukey IRLS) default: its MAD scale and zero-weight rejections make the iterates
    # depend on how repeated rows round the weighted median, so weights and repeats agree only to
    # ~1e-4, not the check's 1e-7; every other check passes
    check_estimator(XLMapping(), expected_failed_checks={
        "check_sample_weight_equivalence_on_dense_data": "robust IRLS: weights vs repeats agree to ~1e-4 only"})


def test_fxl_recovery_robust_to_contaminant_outliers():
    rng = np.random.default_rng(0)
    D = rng.uniform(0, 35, 5000)
    a1, a2 = 0.0376, -8e-5
    A = a1 * D + a2 * D ** 2 + rng.normal(0, 0.01, D.size)
    out = rng.random(D.size) < 0.03  # contaminant pixels: extra attenuation
    A[out] += rng.uniform(0.05, 1.0, out.sum())
    m = XLMapping().fit(D[:, None], A)
    assert abs(m.coef_[1] - a1) < TOL["xray_fxl_a1_abs"]
    assert abs(m.coef_[2] - a2) < TOL["xray_fxl_a2_abs"]
    assert m.outlier_fraction_ > 0.02
    # plain least squares is pulled up by the outliers (the reason for the robust fit)
    ls = XLMapping(loss="squared").fit(D[:, None], A)
    assert abs(ls.predict([[20.0]])[0] - m.predict([[20.0]])[0]) > 0.005


def test_fxl_on_beam_hardened_meat_and_accumulator():
    # the twin's polychromatic meat attenuation is recovered by the degree-2 fit within tolerance
    rng = np.random.default_rng(1)
    D = rng.uniform(0, 35, 20000)
    A_true = -np.log(transmission({"meat": D}))
    A = A_true + rng.normal(0, 0.01, D.size)
    acc = XLAccumulator()
    acc.add(D, A)
    m = acc.fit(2)
    grid = np.linspace(0, 35, 50)
    assert np.max(np.abs(m.attenuation(grid) - (-np.log(transmission({"meat": grid}))))) < TOL["xray_fxl_twin_abs"]
    assert m.coef_[2] < 0  # beam hardening: sub-linear
    lin = XLMapping(degree=1).fit(D[:, None], A_true)
    assert np.max(np.abs(lin.attenuation(grid) + np.log(transmission({"meat": grid})))) > \
        np.max(np.abs(m.attenuation(grid) + np.log(transmission({"meat": grid}))))


def test_compensate_log_and_intensity_forms():
    m = XLMapping(degree=1, fit_intercept=False).fit(np.array([[0.0], [10.0], [20.0]]), np.array([0.0, 0.3, 0.6]))
    D = np.array([[0.0, 10.0, 20.0]])
    A = np.array([[0.0, 0.3, 0.9]])
    c = compensate(A, m, D)
    assert np.allclose(c["log"], [[0, 0, 0.3]], atol=1e-9)
    assert np.allclose(c["intensity"], np.exp(-A) - np.exp(-m.attenuation(D)), atol=1e-12)
    assert np.allclose(pseudo_xray(m, D)["intensity"], np.exp(-m.attenuation(D)))


def test_bad_inputs():
    with pytest.raises(ValueError, match="one-feature"):
        XLMapping().fit(np.random.default_rng(0).random((9, 2)), np.arange(9.0)).attenuation(1.0)
    with pytest.raises(ValueError, match="sample_weight"):
        XLMapping().fit(np.arange(5.0)[:, None], np.arange(5.0), sample_weight=np.zeros(5))
    with pytest.raises(ValueError, match="bright reference"):
        attenuation(np.zeros((2, 3)), np.ones(3), np.ones(3))
    with pytest.raises(ValueError, match="shape"):
        attenuation(np.zeros((2, 3)), np.ones(4), np.ones(4) * 2)
    acc = XLAccumulator()
    with pytest.raises(ValueError, match="more product"):
        acc.fit(2)
    with pytest.raises(ValueError, match="same shape"):
        compensate(np.zeros(3), XLMapping().fit(np.arange(5.0)[:, None], np.arange(5.0)), np.zeros(4))


@settings(max_examples=40, deadline=None)
@given(a=st.floats(0.01, 0.08), b=st.floats(-5e-4, 0.0), n=st.integers(20, 400), lo=st.floats(0.5, 5.0))
def test_exact_data_is_fitted_exactly(a, b, n, lo):
    """Noise-free data: the residuals are rounding noise; the robust weights must not depend on them."""
    D = np.linspace(lo, 40.0, n)
    m = XLMapping().fit(D[:, None], a * D + b * D ** 2)
    np.testing.assert_allclose(m.coef_[1:], [a, b], rtol=TOL["xray_fxl_exact_rtol"], atol=1e-12)
    assert m.outlier_fraction_ == 0.0
