"""The sample types of the walnut data, their class labels (table 5.1, fig. 5.1) and the labels' integers.

These belong to the dataset format: ``labels.csv`` may carry a ``subtype`` column
with one of :data:`SUBTYPES`, and its ``label`` must then be the subtype's class
in :data:`LABEL_OF_SUBTYPE`.  The synthetic source (:mod:`foodvision.sim.walnut`)
draws fragments of these types; the pipeline reads only the labels.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["LABELS", "SUBTYPES", "LABEL_OF_SUBTYPE", "CLASS_NAMES", "label_to_int"]

#: The two classes of the sorter, in the order of the models' ``classes_``.
LABELS: tuple[str, ...] = ("meat", "shell")

#: The four sample types of table 5.1 / fig. 5.1.
SUBTYPES: tuple[str, ...] = ("light_meat", "dark_meat", "shell_inner", "shell_outer")

#: Class label of each subtype.
LABEL_OF_SUBTYPE: dict[str, str] = {
    "light_meat": "meat", "dark_meat": "meat", "shell_inner": "shell", "shell_outer": "shell",
}

#: Integer label -> class name (1 = shell is the positive, rejected class).
CLASS_NAMES: tuple[str, str] = ("meat", "shell")


def label_to_int(labels: Sequence[Any], name: str = "labels") -> np.ndarray:
    """Map ``"shell"``/``"meat"`` (or 1/0) to int labels 1/0, with a clear error.

    Parameters
    ----------
    labels : sequence of str or int, shape (n,)
        ``"shell"``/``"meat"``, or integers 1 (shell) / 0 (meat).
    name : str
        The parameter's name in error messages.

    Returns
    -------
    ndarray of int64, shape (n,)
        1 = shell, 0 = meat (:data:`CLASS_NAMES` is the inverse).

    Raises
    ------
    ValueError
        ``labels`` is not 1-D, or holds another value (its index is named).

    Examples
    --------
    >>> label_to_int(["shell", "meat", "shell"]).tolist()
    [1, 0, 1]
    """
    arr = np.asarray(labels)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if arr.dtype.kind in "iub":
        bad = ~np.isin(arr, (0, 1))
        if bad.any():
            raise ValueError(f"{name} must be 0 (meat) or 1 (shell); got {arr[bad][0]!r} at index "
                             f"{int(np.flatnonzero(bad)[0])}")
        return arr.astype(np.int64)
    out = np.empty(arr.shape[0], dtype=np.int64)
    for i, v in enumerate(arr.tolist()):
        if v == "shell":
            out[i] = 1
        elif v == "meat":
            out[i] = 0
        else:
            raise ValueError(f"{name}[{i}] must be 'shell' or 'meat', got {v!r}")
    return out
