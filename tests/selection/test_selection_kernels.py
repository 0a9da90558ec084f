"""The DJ kernels of SVM-RFE (eq. 5.20) against their definitions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics.pairwise import linear_kernel
from sklearn.svm import SVC
from tolerances import TOL

from foodvision.selection._kernels import linear_dj, ovo_dual_matrix, rbf_dj


def _rbf_direct(A, gamma):
    """exp(-gamma ||a_i - a_j||^2) from explicit differences (no ||a||^2 + ||b||^2 - 2ab cancellation)."""
    return np.exp(-gamma * np.sum((A[:, None, :] - A[None, :, :]) ** 2, axis=-1))


def rbf_dj_literal(X, M, gamma):
    """The multiplicative update in its literal matrix form: ``K(-v) = K * exp(gamma (x_v - x_v^T)^2)``."""
    K = _rbf_direct(X, gamma)
    dj = np.empty(X.shape[1])
    for v in range(X.shape[1]):
        K_minus_v = K * np.exp(gamma * (X[:, v, None] - X[None, :, v]) ** 2)
        dj[v] = 0.5 * np.sum(M * (K - K_minus_v))
    return dj


def dj_from_scratch(X, d, gamma, kernel="rbf"):
    """Eq. 5.20 by definition: every reduced kernel recomputed from the other features.

    ``DJ(v) = 1/2 d^T (K - K(-v)) d``, the difference taken entry by entry: ``J - J(-v)``
    would subtract two O(sum d_i^2) numbers and leave their round-off (~1e-16) in the
    small DJ of weak features, which is the reference's error, not the kernel's.
    """
    def kern(A):
        if A.shape[1] == 0:  # no feature left: every distance is 0, every product 0
            return np.ones((len(A), len(A))) if kernel == "rbf" else np.zeros((len(A), len(A)))
        return _rbf_direct(A, gamma) if kernel == "rbf" else linear_kernel(A)

    K = kern(X)
    return np.array([0.5 * d @ (K - kern(np.delete(X, v, axis=1))) @ d for v in range(X.shape[1])])


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 25), p=st.integers(1, 7), seed=st.integers(0, 2**31 - 1),
       log_gamma=st.floats(-3.0, 1.0))
def test_rbf_dj_matches_definition(n, p, seed, log_gamma):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, p))
    d = rng.standard_normal(n)
    gamma = 10.0 ** log_gamma
    ref = dj_from_scratch(X, d, gamma)
    scale = np.max(np.abs(ref))
    got = rbf_dj(X, np.outer(d, d), gamma)
    lit = rbf_dj_literal(X, np.outer(d, d), gamma)
    np.testing.assert_allclose(got, ref, rtol=0, atol=TOL["selection.dj_rel"] * scale)
    np.testing.assert_allclose(lit, ref, rtol=0, atol=TOL["selection.dj_rel"] * scale)


def test_rbf_dj_no_overflow_for_huge_gamma_distance():
    # gamma (x_iv - x_jv)^2 > 709: exp(t) alone would overflow; K(-v) itself is <= 1.
    X = np.array([[0.0, 0.0], [30.0, 0.1], [0.2, 0.3]])
    d = np.array([1.0, -0.5, -0.5])
    gamma = 1.0
    got = rbf_dj(X, np.outer(d, d), gamma)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, dj_from_scratch(X, d, gamma), rtol=TOL["selection.dj_rel"],
                               atol=TOL["selection.dj_rel"])


@settings(max_examples=20, deadline=None)
@given(n=st.integers(2, 20), p=st.integers(1, 6), seed=st.integers(0, 2**31 - 1))
def test_linear_dj_is_half_w_squared_and_matches_definition(n, p, seed):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, p))
    d = rng.standard_normal(n)
    got = linear_dj(X, d[None, :])
    np.testing.assert_allclose(got, 0.5 * (d @ X) ** 2, rtol=TOL["selection.dj_rel"])
    ref = dj_from_scratch(X, d, None, kernel="linear")
    np.testing.assert_allclose(got, ref, rtol=0, atol=TOL["selection.dj_rel"] * max(1.0, np.abs(ref).max()))


def test_ovo_dual_matrix_reproduces_sklearn_coef():
    # multi-class linear SVC: D @ SV must be scikit-learn's one-vs-one coef_
    rng = np.random.default_rng(3)
    X = rng.standard_normal((90, 4))
    y = np.repeat([0, 1, 2, 3], [20, 25, 20, 25])
    X[:, 0] += y
    X[:, 1] -= 0.7 * y
    svc = SVC(kernel="linear", C=0.5).fit(X, y)
    D = ovo_dual_matrix(svc.dual_coef_, svc.n_support_)
    assert D.shape == (6, svc.support_.size)
    w = D @ svc.support_vectors_
    np.testing.assert_allclose(np.abs(w), np.abs(svc.coef_), rtol=TOL["selection.dj_rel"],
                               atol=TOL["selection.dj_rel"])


def test_ovo_dual_matrix_binary_is_dual_coef():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((30, 3))
    y = (X[:, 0] > 0).astype(int)
    svc = SVC().fit(X, y)
    np.testing.assert_array_equal(ovo_dual_matrix(svc.dual_coef_, svc.n_support_), svc.dual_coef_)


@pytest.mark.parametrize("gamma", [0.05, 0.5])
def test_multiclass_dj_is_sum_over_pairs(gamma):
    rng = np.random.default_rng(1)
    X = rng.standard_normal((60, 4))
    y = np.repeat([0, 1, 2], 20)
    X[:, 0] += y
    svc = SVC(gamma=gamma).fit(X, y)
    D = ovo_dual_matrix(svc.dual_coef_, svc.n_support_)
    Xs = X[svc.support_]
    got = rbf_dj(Xs, D.T @ D, gamma)
    ref = sum(dj_from_scratch(Xs, row, gamma) for row in D)
    np.testing.assert_allclose(got, ref, rtol=0, atol=TOL["selection.dj_rel"] * np.abs(ref).max())


@pytest.mark.parametrize(("n", "p", "gamma"), [(40, 6, 0.05), (40, 7, 0.05), (40, 6, 0.5), (33, 3, 20.0),
                                             (2, 1, 1.0)])
def test_rbf_dj_polynomial_expm1_matches_libm_kernel(n, p, gamma):
    # rbf_dj evaluates expm1 by a Taylor polynomial of t / 2^k and k doublings (vectorised);
    # gamma = 0.05 needs only the in-register doublings, 0.5 and 20 extra passes, all of
    # them must agree with the libm expm1 of the pairwise kernel to a few ulp.
    from foodvision.selection._kernels import _rbf_dj_kernel
    rng = np.random.default_rng(7)
    X = rng.standard_normal((n, p)) * 2.0
    d = rng.standard_normal(n)
    M = np.outer(d, d)
    got = rbf_dj(X, M, gamma)
    ref = _rbf_dj_kernel(X, M, gamma)
    np.testing.assert_allclose(got, ref, rtol=0, atol=TOL["selection.dj_simd_rel"] * np.abs(ref).max())
    assert np.array_equal(np.argsort(got, kind="stable"), np.argsort(ref, kind="stable"))
