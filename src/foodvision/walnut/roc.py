"""Operating points of a shell/meat score: shell recall against meat loss over every threshold."""

from __future__ import annotations

import numpy as np

__all__ = ["roc_curve"]


def roc_curve(scores: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
    """Shell recall and meat loss for every threshold (reject when score >= threshold).

    Parameters
    ----------
    scores : ndarray of float, shape (n,)
        Decision values (higher: more shell-like).
    y : ndarray of int, shape (n,)
        1 = shell, 0 = meat.

    Returns
    -------
    dict of ndarray, each of shape (m + 1,)
        ``threshold`` (``inf`` first, then the m distinct scores, decreasing),
        ``shell_recall`` (fraction of shells with score >= threshold) and
        ``meat_loss`` (fraction of meat with score >= threshold), both
        non-decreasing.

    Examples
    --------
    >>> import numpy as np
    >>> r = roc_curve(np.array([0.9, 0.1, 0.5]), np.array([1, 0, 1]))
    >>> r["shell_recall"].tolist(), r["meat_loss"].tolist()
    ([0.0, 0.5, 1.0, 1.0], [0.0, 0.0, 0.0, 1.0])
    """
    order = np.argsort(-scores, kind="stable")
    s, t = scores[order], y[order]
    n_shell, n_meat = max(int(t.sum()), 1), max(int((1 - t).sum()), 1)
    tp = np.cumsum(t)
    fp = np.cumsum(1 - t)
    # keep the last index of each run of equal scores
    last = np.r_[np.flatnonzero(np.diff(s) != 0), s.size - 1]
    thr = np.r_[np.inf, s[last]]
    recall = np.r_[0.0, tp[last] / n_shell]
    loss = np.r_[0.0, fp[last] / n_meat]
    return {"threshold": thr, "shell_recall": recall, "meat_loss": loss}
