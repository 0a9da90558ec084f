"""Stratified splits and the cross-validation of C and gamma shared by the protocol and the trainer.

Cross-validation works on precomputed Gaussian kernels (one squared-distance
matrix per feature set; :class:`foodvision.walnut._kernels.PrecomputedSVC`), with
``gamma = g / k`` for ``k`` standardised features (``g = 1`` is scikit-learn's
``gamma="scale"`` on standardised data).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from foodvision.walnut._kernels import PrecomputedSVC, sqdist

__all__ = ["DEFAULT_C_GRID", "DEFAULT_G_GRID", "stratified_split", "stratified_folds", "cv_select"]

#: CV grid of C (soft-margin penalty).
DEFAULT_C_GRID: tuple[float, ...] = (1.0, 10.0, 100.0)
#: CV grid of g, with gamma = g / n_features on standardised features.
DEFAULT_G_GRID: tuple[float, ...] = (0.3, 1.0, 3.0)


def stratified_split(y: np.ndarray, test_size: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Stratified random split: per class, ``round(n_c * test_size)`` test samples.

    Parameters
    ----------
    y : ndarray of int, shape (n,)
    test_size : float in (0, 1)
    rng : numpy.random.Generator

    Returns
    -------
    train, test : ndarray of int
        Sorted index arrays.
    """
    test = []
    for c in np.unique(y):
        idx = np.flatnonzero(y == c)
        n_te = int(round(idx.size * test_size))
        test.append(rng.permutation(idx)[:n_te])
    te = np.sort(np.concatenate(test))
    tr = np.setdiff1d(np.arange(y.size), te)
    return tr, te


def stratified_folds(y: np.ndarray, k: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Stratified k folds: the test indices of each (class by class, a random permutation dealt round).

    Parameters
    ----------
    y : ndarray of int, shape (n,)
    k : int
        Number of folds.
    rng : numpy.random.Generator

    Returns
    -------
    list of k ndarrays of int
        Sorted test indices; every sample is in exactly one fold.
    """
    fold_of = np.empty(y.size, dtype=np.int64)
    for c in np.unique(y):
        idx = rng.permutation(np.flatnonzero(y == c))
        fold_of[idx] = np.arange(idx.size) % k
    return [np.flatnonzero(fold_of == f) for f in range(k)]


def cv_select(Z: np.ndarray, y: np.ndarray, C_grid: Sequence[float], g_grid: Sequence[float], folds: int,
              rng: np.random.Generator, D: np.ndarray | None = None) -> tuple[float, float, float]:
    """Choose C and g (gamma = g / n_features) by stratified k-fold CV accuracy.

    Parameters
    ----------
    Z : ndarray, shape (n, k)
        Standardised features of the training split.
    y : ndarray of int, shape (n,)
    C_grid, g_grid : sequences of float
    folds : int
    rng : numpy.random.Generator
        Draws the folds.
    D : ndarray, shape (n, n), optional
        Precomputed squared distances of ``Z``.

    Returns
    -------
    C, g, accuracy : float
        Best pair (ties: the earlier in the grids, listed from the simplest
        model) and its mean CV accuracy.
    """
    Z = np.asarray(Z, dtype=np.float64)
    k = Z.shape[1]
    D = sqdist(Z, Z) if D is None else D
    fl = stratified_folds(y, folds, rng)
    splits = [(np.setdiff1d(np.arange(y.size), te), te) for te in fl]
    splits = [(tr, te) for tr, te in splits if np.unique(y[tr]).size == 2]
    correct = np.zeros((len(g_grid), len(C_grid)))
    for gi, g in enumerate(g_grid):
        for tr, te in splits:
            Dtt = D[np.ix_(tr, tr)]
            Kvt = np.exp(-(g / k) * D[np.ix_(te, tr)])
            Ktt = np.exp(-(g / k) * Dtt)
            for ci, C in enumerate(C_grid):
                m = PrecomputedSVC(C).fit(Ktt, y[tr])
                correct[gi, ci] += int((m.predict(Kvt) == y[te]).sum())
    acc = correct / y.size
    best = (-1.0, float(C_grid[0]), float(g_grid[0]))
    for gi, g in enumerate(g_grid):
        for ci, C in enumerate(C_grid):
            if acc[gi, ci] > best[0] + 1e-12:
                best = (float(acc[gi, ci]), float(C), float(g))
    return best[1], best[2], best[0]
