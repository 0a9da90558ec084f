"""The RBF width ``gamma`` of a support vector machine, as scikit-learn resolves it at fit time."""

from __future__ import annotations

from numbers import Real
from typing import Any

import numpy as np

__all__ = ["resolve_gamma"]


def resolve_gamma(gamma: Any, X: Any) -> float:
    """The numeric ``gamma`` an :class:`sklearn.svm.SVC` uses when fitted on ``X``.

    scikit-learn documents ``gamma="scale"`` as ``1 / (n_features * X.var())``
    and ``gamma="auto"`` as ``1 / n_features``; a number is used as given.  A
    constant ``X`` (variance 0) gives 1.0 under ``"scale"``, as in scikit-learn.

    Parameters
    ----------
    gamma : {"scale", "auto"} or float
        An SVC's ``gamma`` parameter.
    X : array-like of shape (n_samples, n_features)
        The training data the SVC is (or was) fitted on, after any scaling.

    Returns
    -------
    float
        ``K(a, b) = exp(-gamma |a - b|^2)``.

    Raises
    ------
    ValueError
        ``gamma`` is another string, not finite or not positive, or ``X`` is not 2-D.

    Examples
    --------
    >>> import numpy as np
    >>> X = np.array([[0.0, 2.0], [2.0, 0.0]])
    >>> resolve_gamma("scale", X), resolve_gamma("auto", X), resolve_gamma(0.3, X)
    (0.5, 0.5, 0.3)
    """
    X = np.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D (n_samples, n_features), got shape {X.shape}")
    if isinstance(gamma, str):
        if gamma == "scale":
            var = float(X.var())
            return 1.0 / (X.shape[1] * var) if var != 0 else 1.0
        if gamma == "auto":
            return 1.0 / X.shape[1]
        raise ValueError(f"gamma must be 'scale', 'auto' or a positive number, got {gamma!r}")
    if not isinstance(gamma, Real) or not np.isfinite(gamma) or gamma <= 0:
        raise ValueError(f"gamma must be 'scale', 'auto' or a positive number, got {gamma!r}")
    return float(gamma)
