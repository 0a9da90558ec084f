"""Compute kernels of SVM-RFE: the ranking criterion DJ of eq. 5.20.

Private module.  Everything here works on plain float64 arrays that the public
estimator (:mod:`foodvision.selection._svmrfe`) has already validated.

Notation (Guyon et al. 2002, doi:10.1023/A:1012487302797; dissertation eq. 5.20):
with the dual coefficients ``d_i = y_i alpha_i`` of the support vectors held
fixed,

    DJ(v) = 1/2 sum_ij d_i d_j (K_ij - K(-v)_ij),

where ``K(-v)`` is the kernel matrix with feature ``v`` removed.  For several
binary problems (scikit-learn's one-vs-one multi-class SVC) the criteria of
the pairs are summed, which is what ``RFE`` does with ``coef_ ** 2``.  Writing
``M = D^T D`` (``D`` is the ``(n_pairs, n_sv)`` matrix of pairwise dual
coefficients) the sum becomes one quadratic form with weights ``M_ij``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["ovo_dual_matrix", "rbf_dj", "linear_dj"]

# exp(t) overflows float64 beyond ~709.78; above this bound the multiplicative
# update is evaluated in log space (same value, no overflow).
_EXP_SAFE = 700.0


def ovo_dual_matrix(dual_coef: np.ndarray, n_support: np.ndarray) -> np.ndarray:
    """Dual coefficients of every one-vs-one sub-problem of a fitted ``SVC``.

    Parameters
    ----------
    dual_coef : ndarray of shape (n_classes - 1, n_sv)
        ``SVC.dual_coef_`` (libsvm layout: support vectors grouped by class).
    n_support : ndarray of shape (n_classes,)
        ``SVC.n_support_``.

    Returns
    -------
    D : ndarray of shape (n_classes * (n_classes - 1) / 2, n_sv)
        Row ``p`` holds ``y_i alpha_i`` of pair ``p`` (classes ``a < b``, in
        scikit-learn's order) on that pair's support vectors, zero elsewhere.
        For two classes this is ``dual_coef`` itself.
    """
    dual_coef = np.asarray(dual_coef, dtype=np.float64)
    n_classes = len(n_support)
    if n_classes <= 2:
        return dual_coef.reshape(1, -1)
    start = np.concatenate([[0], np.cumsum(n_support)])
    rows = []
    for a in range(n_classes):
        for b in range(a + 1, n_classes):
            row = np.zeros(dual_coef.shape[1])
            sa = slice(start[a], start[a + 1])
            sb = slice(start[b], start[b + 1])
            # libsvm: coefficients of class a's SVs against class b sit in row b-1,
            # those of class b's SVs against class a in row a.
            row[sa] = dual_coef[b - 1, sa]
            row[sb] = dual_coef[a, sb]
            rows.append(row)
    return np.asarray(rows)


@numba.njit(cache=True, nogil=True, fastmath=False)
def _rbf_dj_kernel(Xs, M, gamma):  # pragma: no cover - compiled
    n, p = Xs.shape
    dj = np.zeros(p)
    diff2 = np.empty(p)
    for i in range(n):
        for j in range(i + 1, n):
            m = M[i, j]
            if m == 0.0:
                continue
            d2 = 0.0
            for v in range(p):
                t = Xs[i, v] - Xs[j, v]
                t = t * t
                diff2[v] = t
                d2 += t
            logk = -gamma * d2
            k = math.exp(logk)
            # the diagonal contributes nothing (K(-v)_ii = K_ii = 1) and the
            # matrix is symmetric: sum over i < j, counted once for the 1/2.
            for v in range(p):
                t = gamma * diff2[v]
                if t < _EXP_SAFE:
                    # K_ij - K(-v)_ij = K_ij - K_ij exp(t) = -K_ij expm1(t)
                    dj[v] -= m * k * math.expm1(t)
                else:
                    dj[v] += m * (k - math.exp(logk + t))
    return dj


# expm1 by halving and doubling: s = t / 2^k <= _S_MAX, expm1(s) by its Taylor
# polynomial (degree 11: truncation < 3e-17 relative at s = 1/8), then k times
# expm1(2s) = expm1(s) (expm1(s) + 2), which has no cancellation for s >= 0.
# Plain arithmetic, so the loops over the support vectors vectorise (SIMD),
# where a libm expm1 call per (pair, feature) does not.  _K_REG doublings run in
# registers (k >= _K_REG always: a smaller s only costs nothing); the rare
# k > _K_REG (gamma (x_iv - x_jv)^2 > 4) adds passes over a buffer.
_S_MAX = 0.125
_K_REG = 5
_TAYLOR = tuple(1.0 / math.factorial(n) for n in range(2, 12))  # 1/2!, ..., 1/11!


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def _rbf_dj_simd_kernel(XT, M, gamma, k_doublings):  # pragma: no cover - compiled
    # Row i against the pairs j > i; all inner loops run over slices from 0 so
    # that LLVM sees non-negative indices and vectorises them.  "contract" lets
    # LLVM fuse a * b + c into one FMA (one rounding instead of two).
    p, n = XT.shape
    # gamma * 2^-k is exact (power of two): s = gamma (x_iv - x_jv)^2 / 2^k
    g_inv = gamma * 0.5 ** k_doublings
    extra = k_doublings - _K_REG
    c2, c3, c4, c5, c6, c7, c8, c9, c10, c11 = _TAYLOR
    acc = np.zeros((p, n))
    d2_buf = np.empty(n)
    w_buf = np.empty(n)
    e_buf = np.empty(n)
    for i in range(n - 1):
        j0 = i + 1
        m = n - j0
        d2 = d2_buf[:m]
        w = w_buf[:m]
        for j in range(m):
            d2[j] = 0.0
        for v in range(p):
            a = XT[v, i]
            row = XT[v, j0:]
            for j in range(m):
                t = row[j] - a
                d2[j] += t * t
        Mi = M[i, j0:]
        for j in range(m):
            w[j] = Mi[j] * math.exp(-gamma * d2[j])
        v_start = 0
        if extra <= 0:
            # two features per pass over j: twice the independent work per loaded w[j]
            for v in range(0, p - 1, 2):
                a = XT[v, i]
                b = XT[v + 1, i]
                row = XT[v, j0:]
                row2 = XT[v + 1, j0:]
                accv = acc[v, j0:]
                accv2 = acc[v + 1, j0:]
                for j in range(m):
                    t = row[j] - a
                    s = g_inv * (t * t)
                    e = s * (1.0 + s * (c2 + s * (c3 + s * (c4 + s * (c5 + s * (c6 + s * (
                        c7 + s * (c8 + s * (c9 + s * (c10 + s * c11))))))))))
                    t2 = row2[j] - b
                    s2 = g_inv * (t2 * t2)
                    e2 = s2 * (1.0 + s2 * (c2 + s2 * (c3 + s2 * (c4 + s2 * (c5 + s2 * (c6 + s2 * (
                        c7 + s2 * (c8 + s2 * (c9 + s2 * (c10 + s2 * c11))))))))))
                    for _ in range(_K_REG):
                        e = e * (e + 2.0)
                        e2 = e2 * (e2 + 2.0)
                    wj = w[j]
                    accv[j] -= wj * e
                    accv2[j] -= wj * e2
            v_start = p - p % 2
        for v in range(v_start, p):
            a = XT[v, i]
            row = XT[v, j0:]
            accv = acc[v, j0:]
            if extra <= 0:
                for j in range(m):
                    t = row[j] - a
                    s = g_inv * (t * t)
                    e = s * (1.0 + s * (c2 + s * (c3 + s * (c4 + s * (c5 + s * (c6 + s * (
                        c7 + s * (c8 + s * (c9 + s * (c10 + s * c11))))))))))
                    for _ in range(_K_REG):
                        e = e * (e + 2.0)
                    # K_ij - K(-v)_ij = -K_ij expm1(gamma (x_iv - x_jv)^2), summed per j
                    accv[j] -= w[j] * e
            else:
                eb = e_buf[:m]
                for j in range(m):
                    t = row[j] - a
                    s = g_inv * (t * t)
                    e = s * (1.0 + s * (c2 + s * (c3 + s * (c4 + s * (c5 + s * (c6 + s * (
                        c7 + s * (c8 + s * (c9 + s * (c10 + s * c11))))))))))
                    for _ in range(_K_REG):
                        e = e * (e + 2.0)
                    eb[j] = e
                for _ in range(extra):
                    for j in range(m):
                        eb[j] = eb[j] * (eb[j] + 2.0)
                for j in range(m):
                    accv[j] -= w[j] * eb[j]
    dj = np.zeros(p)
    for v in range(p):
        s = 0.0
        for j in range(n):
            s += acc[v, j]
        dj[v] = s
    return dj


def rbf_dj(Xs: np.ndarray, M: np.ndarray, gamma: float) -> np.ndarray:
    """DJ of eq. 5.20 for the Gaussian kernel, by the multiplicative update.

    ``K(-v)_ij = K_ij * exp(gamma (x_iv - x_jv)^2)``: for every pair of support
    vectors the full kernel value is computed once and each of the ``p`` reduced
    kernels follows from it by one multiplication; no reduced kernel is ever
    recomputed from the remaining ``p - 1`` features.  ``K_ij - K(-v)_ij`` is
    evaluated as ``-K_ij expm1(gamma (x_iv - x_jv)^2)`` to keep the small DJ of
    weak features accurate.  ``expm1`` is evaluated by a Taylor polynomial of
    ``t / 2^k`` followed by ``k`` doublings ``expm1(2s) = expm1(s) (expm1(s) + 2)``
    (a few ulp; ``k`` fixed per call from the largest ``gamma (x_iv - x_jv)^2``),
    so that the loop over the support vectors runs in SIMD lanes.  If some
    ``gamma (x_iv - x_jv)^2`` exceeds 700 (``exp`` would overflow) the update is
    evaluated in log space instead, pair by pair.

    Parameters
    ----------
    Xs : ndarray of shape (n_sv, p)
        Support vectors on the surviving features.
    M : ndarray of shape (n_sv, n_sv)
        ``D^T D`` from :func:`ovo_dual_matrix` (``d d^T`` for a binary SVC).
    gamma : float
        RBF parameter of the trained SVM, ``K = exp(-gamma ||x_i - x_j||^2)``.

    Returns
    -------
    dj : ndarray of shape (p,)
    """
    Xs = np.ascontiguousarray(Xs, dtype=np.float64)
    M = np.ascontiguousarray(M, dtype=np.float64)
    gamma = float(gamma)
    if Xs.shape[0] < 2:
        return np.zeros(Xs.shape[1])
    t_max = gamma * float(np.max(np.ptp(Xs, axis=0))) ** 2
    if not t_max < _EXP_SAFE:
        return _rbf_dj_kernel(Xs, M, gamma)
    k = _K_REG
    while t_max * 0.5 ** k > _S_MAX:
        k += 1
    return _rbf_dj_simd_kernel(np.ascontiguousarray(Xs.T), M, gamma, k)


def linear_dj(Xs: np.ndarray, D: np.ndarray) -> np.ndarray:
    """DJ of eq. 5.20 for the linear kernel: Guyon's ``w_v^2 / 2``.

    With ``K = X X^T``, ``K(-v) = K - x_v x_v^T`` and
    ``DJ(v) = 1/2 sum_p (d_p^T x_v)^2 = 1/2 sum_p w_pv^2``.

    Parameters
    ----------
    Xs : ndarray of shape (n_sv, p)
    D : ndarray of shape (n_pairs, n_sv)

    Returns
    -------
    dj : ndarray of shape (p,)
    """
    w = D @ Xs
    return 0.5 * np.sum(w * w, axis=0)
