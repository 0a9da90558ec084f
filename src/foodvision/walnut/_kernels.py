"""Computational kernels of the walnut protocol (vectorised numpy around scikit-learn's SVC).

Private: :mod:`foodvision.walnut.protocol` is the public interface.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["sqdist", "PrecomputedSVC", "svc_gamma", "svc_decision", "path_accuracy"]


def sqdist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances between the rows of A (n, k) and B (m, k): (n, m), >= 0."""
    aa = np.einsum("ij,ij->i", A, A)
    bb = np.einsum("ij,ij->i", B, B)
    D = aa[:, None] + bb[None, :] - 2.0 * (A @ B.T)
    np.maximum(D, 0.0, out=D)
    return D


class PrecomputedSVC:
    """Binary C-SVC on a precomputed Gaussian kernel, with a numpy decision function.

    Fits :class:`sklearn.svm.SVC` (``kernel="precomputed"``, its defaults:
    tolerance 1e-3, shrinking) through the public API and keeps only the
    support indices, dual coefficients and intercept, so that the protocol's
    many small predictions on precomputed kernels are plain matrix products.
    Labels must be 0/1; ``decision_function > 0`` means class 1.
    (:func:`foodvision.walnut.protocol.run_trial` switches scikit-learn's
    per-call validation off around the trial, which leaves libsvm's own time.)
    """

    def __init__(self, C: float) -> None:
        self.C = float(C)

    def fit(self, K: np.ndarray, y: np.ndarray) -> PrecomputedSVC:
        from sklearn.svm import SVC

        m = SVC(kernel="precomputed", C=self.C).fit(K, y)
        self.support_, self.coef_, self.b_ = m.support_, m.dual_coef_[0], float(m.intercept_[0])
        return self

    def decision_function(self, K: np.ndarray) -> np.ndarray:
        return K[:, self.support_] @ self.coef_ + self.b_

    def predict(self, K: np.ndarray) -> np.ndarray:
        return (self.decision_function(K) > 0).astype(np.int64)


def svc_gamma(svc: Any) -> float:
    """The numeric RBF ``gamma`` of a fitted SVC from its public ``gamma`` parameter.

    ``"scale"`` and ``"auto"`` depend on the training data, which a fitted SVC
    does not keep: for those, give the gamma explicitly (resolve it at fit time
    with :func:`foodvision.selection.resolve_gamma`).
    """
    g = svc.gamma
    if isinstance(g, str):
        raise ValueError(f"svc.gamma is {g!r}, which depends on the training data: pass the numeric gamma "
                         "resolved at fit time (foodvision.selection.resolve_gamma(svc.gamma, X_train))")
    return float(g)


def svc_decision(svc: Any, X: np.ndarray, gamma: float | None = None) -> np.ndarray:
    """Decision values of a fitted binary RBF SVC from its support vectors (numpy).

    Equal to ``svc.decision_function(X)`` (checked in the tests) without
    scikit-learn's per-call input validation, which dominates for the 2 x 56
    stage SVMs scored per trial.  ``gamma`` defaults to :func:`svc_gamma`.
    """
    g = svc_gamma(svc) if gamma is None else float(gamma)
    K = np.exp(-g * sqdist(X, svc.support_vectors_))
    return K @ svc.dual_coef_[0] + svc.intercept_[0]


def path_accuracy(rfe: Any, Ztr: np.ndarray, ytr: np.ndarray, Zte: np.ndarray, yte: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Training and test accuracy of every stage SVM of one elimination (fig. 5.8).

    The stage SVMs' support vectors are training samples (``svc.support_``), so
    the squared distances on a stage's features are those on all features minus
    the contributions of the features eliminated so far: one distance matrix,
    then one rank-one-per-feature update per stage.
    """
    m = Ztr.shape[1]
    Dtr, Dte = sqdist(Ztr, Ztr), sqdist(Zte, Ztr)
    order = list(rfe.elimination_order_)
    n_removed = 0
    res: dict[int, tuple[float, float]] = {}
    # path_gamma_: each stage SVM's gamma as SVMRFE resolved it on that stage's features
    stages = zip(rfe.path_n_features_, rfe.path_estimators_, rfe.path_gamma_)
    for k, svc, g in sorted(stages, key=lambda kv: -kv[0]):
        while n_removed < m - int(k):
            v = order[n_removed]
            Dtr -= (Ztr[:, v, None] - Ztr[None, :, v]) ** 2
            Dte -= (Zte[:, v, None] - Ztr[None, :, v]) ** 2
            n_removed += 1
        sv = svc.support_
        coef, b, cls = svc.dual_coef_[0], svc.intercept_[0], svc.classes_
        dtr = np.exp(-g * np.maximum(Dtr[:, sv], 0.0)) @ coef + b
        dte = np.exp(-g * np.maximum(Dte[:, sv], 0.0)) @ coef + b
        res[int(k)] = (float(np.mean(cls[(dtr > 0).astype(int)] == ytr)),
                       float(np.mean(cls[(dte > 0).astype(int)] == yte)))
    ks = list(rfe.path_n_features_)
    return np.array([res[int(k)][0] for k in ks]), np.array([res[int(k)][1] for k in ks])
