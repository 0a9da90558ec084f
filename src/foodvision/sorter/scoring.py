"""Scores of feature rows for the sorter: the model's RBF SVM as one compiled, GIL-free kernel.

:func:`compile_rbf` turns a binary RBF :class:`~foodvision.walnut.model.WalnutModel`
into a :class:`CompiledRBF` (scaler mean and scale, support vectors, dual
coefficients, intercept, gamma) whose :meth:`CompiledRBF.decision` computes the
decision values and the largest standardised feature magnitude of each row in
one pass (:func:`foodvision.sorter._kernels.rbf_decision`).  It is used only if
it reproduces the model's own decision function on probe rows (its support
vectors and the training mean) to 1e-9; otherwise the sorter uses the model's
method.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from foodvision.sorter import _kernels

__all__ = ["CompiledRBF", "compile_rbf"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CompiledRBF:
    """The arrays of a binary RBF SVM on standardised features.

    Attributes
    ----------
    mean, scale : ndarray of float64, shape (k,)
        Standardisation: ``z = (x - mean) / scale``.
    support_vectors : ndarray of float64, shape (n_sv, k)
        In standardised units.
    dual_coef : ndarray of float64, shape (n_sv,)
    intercept : float
    gamma : float
        RBF width: ``K(a, b) = exp(-gamma |a - b|^2)``.
    """

    mean: np.ndarray
    scale: np.ndarray
    support_vectors: np.ndarray
    dual_coef: np.ndarray
    intercept: float
    gamma: float

    def decision(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decision values (> 0: class 1) and max |standardised feature| of feature rows.

        Parameters
        ----------
        F : ndarray of float, shape (n, k)
            Raw (unstandardised) feature rows.

        Returns
        -------
        scores, zmax : ndarray of float64, shape (n,)
        """
        F = np.ascontiguousarray(F, np.float64)
        if F.ndim != 2 or F.shape[1] != self.mean.size:
            raise ValueError(f"F must have shape (n, {self.mean.size}), got {F.shape}")
        out, zm = np.empty(len(F)), np.empty(len(F))
        _kernels.rbf_decision(F, self.mean, self.scale, self.support_vectors, self.dual_coef, self.intercept,
                              self.gamma, out, zm)
        return out, zm


def _model_gamma(model: Any) -> float | None:
    gamma = getattr(model, "gamma", None)
    if gamma is None:                     # a duck-typed model: only a numeric SVC gamma is usable
        gamma = getattr(model.svc, "gamma", None)
    try:
        return float(gamma)
    except (TypeError, ValueError):
        return None


def compile_rbf(model: Any) -> CompiledRBF | None:
    """The compiled decision function of ``model``, or None when it cannot be used.

    Parameters
    ----------
    model : foodvision.walnut.model.WalnutModel
        A model with a binary (classes 0, 1) RBF ``svc``, a fitted ``scaler``
        and ``gamma``.

    Returns
    -------
    CompiledRBF or None
        None for another kernel or classes, a gamma that is not a number, or
        when the compiled values differ from ``model.decision_function_features``
        by more than 1e-9 on probe rows (the caller then uses the model's method).
    """
    try:
        svc, sc = model.svc, model.scaler
        gamma = _model_gamma(model)
        if svc.kernel != "rbf" or list(svc.classes_) != [0, 1] or gamma is None:
            _log.info("compiled RBF decision not used: kernel %r, classes %s, gamma %r",
                      svc.kernel, list(svc.classes_), gamma)
            return None
        c = CompiledRBF(np.ascontiguousarray(sc.mean_, np.float64), np.ascontiguousarray(sc.scale_, np.float64),
                        np.ascontiguousarray(svc.support_vectors_, np.float64),
                        np.ascontiguousarray(svc.dual_coef_[0], np.float64), float(svc.intercept_[0]), gamma)
        probe = c.support_vectors[:8] * c.scale + c.mean           # support vectors back in feature units
        probe = np.vstack([probe, c.mean[None, :]])
        ref = np.asarray(model.decision_function_features(probe), np.float64)
        got, _ = c.decision(probe)
        if not np.allclose(got, ref, rtol=1e-9, atol=1e-9):
            _log.warning("compiled RBF decision differs from the model's by %.3g: using the model's method",
                         float(np.abs(got - ref).max()))
            return None
        return c
    except Exception as exc:  # noqa: BLE001 - any doubt: use the model's own method
        _log.warning("compiled RBF decision not used (%s: %s): using the model's method", type(exc).__name__, exc)
        return None
