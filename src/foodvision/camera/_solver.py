"""The least-squares solve shared by the camera calibrations (private).

Levenberg-Marquardt (MINPACK through :func:`scipy.optimize.least_squares`)
with analytic Jacobians, column scaling from the Jacobian and tight
tolerances, and the guard that keeps an excursion of the optimiser into a
region where the model is undefined (a point behind the camera, beyond the
distortion fold, f <= 0) from producing NaN: such residuals become a large
finite value with a zero Jacobian row, so LM steps back.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import OptimizeResult, least_squares

__all__ = ["BIG_RESIDUAL", "guard_nonfinite", "invalid_residuals", "solve_lm", "stopped_early"]

#: residual given to a point the model cannot image during an LM excursion
BIG_RESIDUAL = 1e6


def guard_nonfinite(r: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Replace non-finite residuals by :data:`BIG_RESIDUAL` (zero Jacobian row), non-finite Jacobian entries by 0.

    Parameters
    ----------
    r : ndarray, shape (M,)
        Residuals (changed in place).
    J : ndarray, shape (M, P)
        Their Jacobian (changed in place).

    Returns
    -------
    r, J : the same arrays.
    """
    bad = ~np.isfinite(r)
    if bad.any():
        r[bad] = BIG_RESIDUAL
        J[bad] = 0.0
    J[~np.isfinite(J)] = 0.0
    return r, J


def invalid_residuals(m: int, p: int, jac: bool):
    """Residuals (and a zero Jacobian) of a parameter vector that makes no valid camera."""
    r = np.full(m, BIG_RESIDUAL)
    return (r, np.zeros((m, p))) if jac else r


def solve_lm(fun: Callable, x0: np.ndarray, max_nfev: int) -> OptimizeResult:
    """Levenberg-Marquardt on ``fun(x, jac=False) -> r`` / ``fun(x, jac=True) -> (r, J)``.

    Parameters
    ----------
    fun : callable
        Residual function with the ``jac`` switch above.
    x0 : ndarray, shape (P,)
        Start.
    max_nfev : int
        Function-evaluation budget.

    Returns
    -------
    scipy.optimize.OptimizeResult
    """
    return least_squares(lambda x: fun(x, jac=False), x0, jac=lambda x: fun(x, jac=True)[1],
                         method="lm", x_scale="jac", max_nfev=max_nfev, xtol=1e-15, ftol=1e-15, gtol=1e-15)


def stopped_early(res: OptimizeResult) -> bool:
    """True when a :func:`least_squares` result ran out of evaluations."""
    return int(res.status) == 0
