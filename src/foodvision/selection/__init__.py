"""Feature selection: Gaussian-kernel SVM-RFE (dissertation section 5.4.2).

:class:`SVMRFE` ranks features by the change of the SVM dual objective when a
feature is removed (eq. 5.20) and is a scikit-learn selector and classifier;
:class:`SVMRFECV` picks the number of features by cross-validation.
:func:`resolve_gamma` gives the numeric RBF width an SVC uses (``"scale"``,
``"auto"`` resolved as scikit-learn documents).  See ``docs/selection.md``.
"""

from ._svmrfe import SVMRFE, SVMRFECV
from .gamma import resolve_gamma

__all__ = ["SVMRFE", "SVMRFECV", "resolve_gamma"]
