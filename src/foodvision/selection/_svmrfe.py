"""Gaussian-kernel SVM-RFE (dissertation section 5.4.2) as a scikit-learn selector."""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, _fit_context
from sklearn.feature_selection import SelectorMixin
from sklearn.metrics import check_scoring
from sklearn.model_selection import check_cv
from sklearn.svm import SVC
from sklearn.utils._param_validation import Interval, RealNotInt, StrOptions
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from ._kernels import linear_dj, ovo_dual_matrix, rbf_dj
from .gamma import resolve_gamma

__all__ = ["SVMRFE", "SVMRFECV"]


def _svc_params(est):
    return dict(C=est.C, kernel=est.kernel, class_weight=est.class_weight, tol=est.tol,
                cache_size=est.cache_size, max_iter=est.max_iter)


def _dj(svc, Xsub, gamma, kernel):
    """Ranking criterion DJ (eq. 5.20) of every column of ``Xsub`` for a fitted ``svc``."""
    D = ovo_dual_matrix(svc.dual_coef_, svc.n_support_)
    Xs = Xsub[svc.support_]  # support vectors only: alphas of the others are zero
    if kernel == "linear":
        return linear_dj(Xs, D)
    return rbf_dj(Xs, D.T @ D, gamma)


def _eliminate(est, X, y, n_keep, step, on_stage=None, max_stages=None):
    """One backward elimination of all features down to one.

    Returns a dict with the stage records; ``on_stage(features, svc)`` is called
    for every trained stage SVM (``features`` sorted ascending).  ``max_stages``
    (benchmarks: the first stages only) stops after that many removal stages,
    before the next fit; the result then has no ``kept`` selection.
    """
    n_features = X.shape[1]
    params = _svc_params(est)
    support = np.ones(n_features, dtype=bool)
    order, scores = [], []
    stages_n, stages_est, stages_gamma = [], [], []
    kept = None
    while True:
        features = np.flatnonzero(support)
        Xsub = X[:, features]
        gamma = resolve_gamma(est.gamma, Xsub) if est.kernel == "rbf" else None
        svc = SVC(gamma=gamma if gamma is not None else "scale", **params)
        if est.verbose > 0:
            print(f"SVMRFE: fitting SVC with {len(features)} features.")
        svc.fit(Xsub, y)
        stages_n.append(len(features))
        stages_est.append(svc)
        stages_gamma.append(np.nan if gamma is None else gamma)
        if on_stage is not None:
            on_stage(features, svc)
        if len(features) == n_keep:
            kept = (support.copy(), svc, gamma)
        if len(features) == 1:
            order.append(int(features[0]))
            scores.append(np.nan)
            break
        dj = _dj(svc, Xsub, gamma, est.kernel)
        ranks = np.argsort(dj, kind="stable")
        # as scikit-learn's RFE: never step over n_features_to_select
        target = n_keep if len(features) > n_keep else 1
        n_remove = min(step, len(features) - target)
        removed = features[ranks[:n_remove]]
        order.extend(int(f) for f in removed)
        scores.extend(float(s) for s in dj[ranks[:n_remove]])
        support[removed] = False
        if max_stages is not None and len(stages_n) >= max_stages:
            break
    return dict(order=np.asarray(order, dtype=np.intp), scores=np.asarray(scores),
                stages_n=np.asarray(stages_n, dtype=np.intp), stages_est=stages_est,
                stages_gamma=np.asarray(stages_gamma, dtype=float), kept=kept)


def _n_keep(n_features_to_select, n_features):
    if n_features_to_select is None:
        return max(1, n_features // 2)
    if isinstance(n_features_to_select, Integral):
        if n_features_to_select > n_features:
            raise ValueError(
                f"n_features_to_select={n_features_to_select} is larger than the number of "
                f"features in X ({n_features}); pass an int <= {n_features}, a fraction in "
                f"(0, 1], or None for half of the features.")
        return int(n_features_to_select)
    return max(1, int(n_features * n_features_to_select))


def _n_step(step, n_features):
    if 0.0 < step < 1.0:
        return int(max(1, step * n_features))
    return int(step)


class _SVMRFEBase(ClassifierMixin, SelectorMixin, BaseEstimator):
    """Shared machinery: SVC parameters, delegation and the selector mask."""

    _parameter_constraints: dict = {
        "C": [Interval(Real, 0.0, None, closed="neither")],
        "gamma": [StrOptions({"scale", "auto"}), Interval(Real, 0.0, None, closed="neither")],
        "kernel": [StrOptions({"rbf", "linear"})],
        "step": [Interval(Integral, 0, None, closed="neither"),
                 Interval(RealNotInt, 0, 1, closed="neither")],
        "class_weight": [StrOptions({"balanced"}), dict, None],
        "tol": [Interval(Real, 0.0, None, closed="neither")],
        "cache_size": [Interval(Real, 0, None, closed="neither")],
        "max_iter": [Interval(Integral, -1, None, closed="left")],
        "verbose": ["verbose"],
    }

    def _validate_xy(self, X, y):
        X, y = validate_data(self, X, y, accept_sparse=False, dtype=np.float64,
                             ensure_min_samples=2)
        check_classification_targets(y)
        return X, y

    def _store_path(self, res, n_features):
        self.elimination_order_ = res["order"]
        self.elimination_scores_ = res["scores"]
        full = np.empty(n_features, dtype=np.intp)
        full[res["order"]] = np.arange(n_features, 0, -1)
        self.full_ranking_ = full
        self.path_n_features_ = res["stages_n"]
        self.path_estimators_ = res["stages_est"]
        self.path_gamma_ = res["stages_gamma"]

    def _store_selection(self, res, n_keep):
        support, svc, gamma = res["kept"]
        self.support_ = support
        self.n_features_ = int(support.sum())
        # scikit-learn RFE semantics: the kept features rank 1, the others rank
        # 2, 3, ... by the batch in which they were removed (last batch = 2).
        ranking = np.ones(self.n_features_in_, dtype=np.intp)
        stages = res["stages_n"]
        n_batches = int(np.count_nonzero(stages > n_keep))
        removed = stages[:n_batches] - stages[1:n_batches + 1]
        pos = 0
        for b, size in enumerate(removed):
            ranking[res["order"][pos:pos + size]] = n_batches - b + 1
            pos += size
        self.ranking_ = ranking
        self.estimator_ = svc
        self.gamma_ = gamma if gamma is not None else np.nan
        self.classes_ = svc.classes_
        self.n_iter_ = svc.n_iter_

    def _get_support_mask(self):
        check_is_fitted(self, "support_")
        return self.support_

    def path_support(self, n_features):
        """Boolean mask of the best ``n_features`` features of the elimination.

        Parameters
        ----------
        n_features : int
            Number of features to keep, ``1 <= n_features <= n_features_in_``.

        Returns
        -------
        mask : ndarray of shape (n_features_in_,), dtype bool
            The last ``n_features`` entries of ``elimination_order_``.
        """
        check_is_fitted(self, "elimination_order_")
        if not isinstance(n_features, Integral) or not 1 <= n_features <= self.n_features_in_:
            raise ValueError(
                f"n_features must be an int in [1, {self.n_features_in_}], got {n_features!r}.")
        mask = np.zeros(self.n_features_in_, dtype=bool)
        mask[self.elimination_order_[self.n_features_in_ - n_features:]] = True
        return mask

    def path_score(self, X, y):
        """Accuracy of every stage SVM of the elimination on ``(X, y)``.

        One elimination run trains an SVM on each nested subset (the survivors
        of each stage); this scores those SVMs without refitting, e.g. the
        accuracy-vs-number-of-features curve of the dissertation's fig. 5.8.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features_in_)
        y : array-like of shape (n_samples,)

        Returns
        -------
        scores : ndarray of shape (len(path_n_features_),)
            Accuracy of the stage SVM that used ``path_n_features_[i]`` features.
        """
        check_is_fitted(self, "path_estimators_")
        X = validate_data(self, X, reset=False, accept_sparse=False, dtype=np.float64)
        y = np.asarray(y)
        if y.shape != (X.shape[0],):
            raise ValueError(f"y must have shape ({X.shape[0]},) to match X, got {y.shape}.")
        out = np.empty(len(self.path_estimators_))
        for i, (k, svc) in enumerate(zip(self.path_n_features_, self.path_estimators_)):
            out[i] = svc.score(X[:, np.flatnonzero(self.path_support(int(k)))], y)
        return out

    def predict(self, X):
        """Class labels from ``estimator_`` on the selected features.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features_in_)

        Returns
        -------
        y : ndarray of shape (n_samples,)
        """
        check_is_fitted(self)
        return self.estimator_.predict(self.transform(X))

    def decision_function(self, X):
        """``estimator_.decision_function`` on the selected features.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features_in_)

        Returns
        -------
        scores : ndarray of shape (n_samples,) or (n_samples, n_classes)
        """
        check_is_fitted(self)
        return self.estimator_.decision_function(self.transform(X))

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = True
        tags.input_tags.sparse = False
        tags.input_tags.allow_nan = False
        return tags


class SVMRFE(_SVMRFEBase):
    """Recursive feature elimination with a Gaussian-kernel (or linear) SVM.

    SVM-RFE (Guyon et al. 2002) as described in section 5.4.2 of the
    dissertation: train an :class:`~sklearn.svm.SVC` on the surviving features;
    for each surviving feature ``v`` compute the change of the dual objective
    when ``v`` is removed with the alphas held fixed (eq. 5.20),

        DJ(v) = 1/2 sum_ij a_i a_j y_i y_j (K_ij - K(-v)_ij);

    remove the ``step`` features with the smallest DJ and repeat.  Only support
    vectors enter the sum (the other alphas are zero), and for the Gaussian
    kernel each reduced kernel is the multiplicative update
    ``K(-v)_ij = K_ij * exp(gamma (x_iv - x_jv)^2)`` of the trained one: no
    reduced kernel is recomputed from scratch.  With ``kernel="linear"`` DJ is
    Guyon's ``w_v^2 / 2`` and the ranking equals that of
    ``sklearn.feature_selection.RFE(SVC(kernel="linear"))``.  For more than two
    classes the DJ of scikit-learn's one-vs-one sub-problems are summed.

    The elimination always continues down to one feature, so that one fit
    gives the full order (``elimination_order_``) and an SVM for every nested
    subset (``path_estimators_``); ``support_``, ``ranking_`` and
    ``estimator_`` follow ``n_features_to_select`` exactly as scikit-learn's
    ``RFE`` does.

    Parameters
    ----------
    C : float, default=1.0
        SVC regularisation parameter (> 0).
    gamma : {"scale", "auto"} or float, default="scale"
        RBF parameter, ``K = exp(-gamma ||x - x'||^2)`` (``gamma = 1 / (2
        sigma^2)`` of the dissertation's Gaussian kernel).  "scale" is
        scikit-learn's ``1 / (n_features * X.var())`` and "auto" is
        ``1 / n_features``, both evaluated on the CURRENT feature subset at
        every stage (so each stage SVM equals ``SVC(gamma="scale")`` fitted on
        that subset); a float is held fixed.  Within a stage the DJ of all
        features use the gamma of that stage's SVM.  Ignored for
        ``kernel="linear"``.
    kernel : {"rbf", "linear"}, default="rbf"
    n_features_to_select : int, float or None, default=None
        Number of features kept in ``support_``: an int >= 1, a fraction in
        (0, 1] of the features, or None for half of them (at least one).
    step : int or float, default=1
        Features removed per stage: an int >= 1, or a fraction in (0, 1) of the
        initial number of features (at least 1).  The last stage before
        ``n_features_to_select`` removes fewer if needed.
    class_weight, tol, cache_size, max_iter
        Passed to every :class:`~sklearn.svm.SVC`.
    verbose : int, default=0
        Print one line per stage when > 0.

    Attributes
    ----------
    support_ : ndarray of shape (n_features_in_,), dtype bool
        The selected features.
    n_features_ : int
        Number of selected features.
    ranking_ : ndarray of shape (n_features_in_,), dtype int
        scikit-learn RFE ranking: 1 for the selected features, then 2, 3, ...
        for the stages of elimination (larger = removed earlier).  With
        ``step=1`` and ``n_features_to_select=1`` the ranks are 1..n.
    full_ranking_ : ndarray of shape (n_features_in_,), dtype int
        Distinct ranks 1..n from the full elimination (1 = kept longest),
        whatever ``n_features_to_select``; within one stage removed with
        ``step > 1``, a smaller DJ gives a larger rank.
    elimination_order_ : ndarray of shape (n_features_in_,), dtype int
        Feature indices in the order removed; the last entry survived longest.
        ``elimination_order_[-k:]`` is the selected subset of size k.
    elimination_scores_ : ndarray of shape (n_features_in_,)
        DJ of each feature of ``elimination_order_`` at its removal (NaN for
        the last one).
    estimator_ : SVC
        The SVM trained on the selected features (``X[:, support_]``).
    gamma_ : float
        RBF parameter of ``estimator_`` (NaN for the linear kernel).
    classes_ : ndarray of shape (n_classes,)
    n_iter_ : ndarray of shape (n_classes * (n_classes - 1) // 2,)
        ``estimator_.n_iter_``.
    path_n_features_ : ndarray of shape (n_stages,)
        Number of features of each stage, descending, down to 1.
    path_estimators_ : list of SVC
        The SVM of each stage, trained on ``X[:, path_support(k)]``.
    path_gamma_ : ndarray of shape (n_stages,)
    n_features_in_ : int
    feature_names_in_ : ndarray of shape (n_features_in_,)
        Defined only when X has string feature names.

    See Also
    --------
    SVMRFECV : picks the number of features by cross-validation.
    sklearn.feature_selection.RFE : for estimators with ``coef_``.

    References
    ----------
    Guyon, I., Weston, J., Barnhill, S., Vapnik, V. (2002). Gene selection for
    cancer classification using support vector machines. Machine Learning 46,
    389-422. doi:10.1023/A:1012487302797

    Examples
    --------
    >>> from sklearn.datasets import make_classification
    >>> from foodvision.selection import SVMRFE
    >>> X, y = make_classification(n_samples=120, n_features=8, n_informative=3,
    ...                            shuffle=False, random_state=0)
    >>> sel = SVMRFE(n_features_to_select=3).fit(X, y)
    >>> sel.transform(X).shape
    (120, 3)
    >>> sel.path_support(2).sum()
    np.int64(2)
    """

    _parameter_constraints: dict = {
        **_SVMRFEBase._parameter_constraints,
        "n_features_to_select": [None, Interval(RealNotInt, 0, 1, closed="right"),
                                 Interval(Integral, 0, None, closed="neither")],
    }

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        # as scikit-learn's RFE: by default half of the features are dropped
        # whatever their use, so the generic accuracy bar of check_estimator
        # (> 0.83 on 2-feature blobs, i.e. with ONE feature left) does not apply.
        tags.classifier_tags.poor_score = True
        return tags

    def __init__(self, *, C=1.0, gamma="scale", kernel="rbf", n_features_to_select=None, step=1,
                 class_weight=None, tol=1e-3, cache_size=200, max_iter=-1, verbose=0):
        self.C = C
        self.gamma = gamma
        self.kernel = kernel
        self.n_features_to_select = n_features_to_select
        self.step = step
        self.class_weight = class_weight
        self.tol = tol
        self.cache_size = cache_size
        self.max_iter = max_iter
        self.verbose = verbose

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y):
        """Run the elimination and fit ``estimator_`` on the selected features.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training features (standardise them first: the RBF kernel is not
            scale invariant).
        y : array-like of shape (n_samples,)
            Class labels.

        Returns
        -------
        self : SVMRFE
        """
        X, y = self._validate_xy(X, y)
        n_features = X.shape[1]
        n_keep = _n_keep(self.n_features_to_select, n_features)
        res = _eliminate(self, X, y, n_keep, _n_step(self.step, n_features))
        self._store_path(res, n_features)
        self._store_selection(res, n_keep)
        return self


class SVMRFECV(_SVMRFEBase):
    """SVM-RFE with the number of features chosen by cross-validation.

    For every split of ``cv`` one elimination (see :class:`SVMRFE`) runs on the
    training part; the SVM it trains at each stage is scored on the held-out
    part (no extra fits).  The number of features with the best mean score
    (the smallest such number on ties) is then selected by an
    :class:`SVMRFE` fitted on all of ``X``.

    Parameters
    ----------
    C, gamma, kernel, step, class_weight, tol, cache_size, max_iter, verbose
        As in :class:`SVMRFE`.
    min_features_to_select : int, default=1
        Smallest number of features considered.
    cv : int, cross-validation generator or iterable, default=5
        As in :func:`sklearn.model_selection.check_cv` (stratified for
        classifiers).
    scoring : str, callable or None, default=None
        Scorer for the held-out parts (None: accuracy).

    Attributes
    ----------
    n_features_ : int
        The chosen number of features.
    cv_results_ : dict of ndarrays
        ``"n_features"`` (ascending), ``"mean_test_score"``,
        ``"std_test_score"`` and ``"split{k}_test_score"``.
    support_, ranking_, full_ranking_, elimination_order_, elimination_scores_,
    estimator_, gamma_, classes_, path_n_features_, path_estimators_,
    path_gamma_, n_features_in_, feature_names_in_
        As in :class:`SVMRFE`, from the final fit on all of ``X``.

    References
    ----------
    Guyon et al. (2002), doi:10.1023/A:1012487302797.
    """

    _parameter_constraints: dict = {
        **_SVMRFEBase._parameter_constraints,
        "min_features_to_select": [Interval(Integral, 0, None, closed="neither")],
        "cv": ["cv_object"],
        "scoring": [None, str, callable],
    }

    def __init__(self, *, C=1.0, gamma="scale", kernel="rbf", step=1, min_features_to_select=1,
                 cv=5, scoring=None, class_weight=None, tol=1e-3, cache_size=200, max_iter=-1,
                 verbose=0):
        self.C = C
        self.gamma = gamma
        self.kernel = kernel
        self.step = step
        self.min_features_to_select = min_features_to_select
        self.cv = cv
        self.scoring = scoring
        self.class_weight = class_weight
        self.tol = tol
        self.cache_size = cache_size
        self.max_iter = max_iter
        self.verbose = verbose

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y):
        """Cross-validate the number of features, then fit on all of ``X``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : array-like of shape (n_samples,)

        Returns
        -------
        self : SVMRFECV
        """
        X, y = self._validate_xy(X, y)
        n_features = X.shape[1]
        if self.min_features_to_select > n_features:
            raise ValueError(
                f"min_features_to_select={self.min_features_to_select} is larger than the "
                f"number of features in X ({n_features}); pass an int <= {n_features}.")
        step = _n_step(self.step, n_features)
        cv = check_cv(self.cv, y, classifier=True)
        scorer = check_scoring(SVC(), scoring=self.scoring)
        n_keep = self.min_features_to_select
        split_scores = []
        for train, test in cv.split(X, y):
            rows = {}

            def on_stage(features, svc, rows=rows, test=test):
                if len(features) >= n_keep:
                    rows[len(features)] = scorer(svc, X[test][:, features], y[test])

            _eliminate(self, X[train], y[train], n_keep, step, on_stage)
            split_scores.append(rows)
        n_grid = np.array(sorted(split_scores[0]), dtype=np.intp)
        scores = np.array([[s[k] for k in n_grid] for s in split_scores])
        mean = scores.mean(axis=0)
        best = int(n_grid[np.flatnonzero(mean == mean.max())[0]])
        self.cv_results_ = {"n_features": n_grid, "mean_test_score": mean,
                            "std_test_score": scores.std(axis=0)}
        for k, row in enumerate(scores):
            self.cv_results_[f"split{k}_test_score"] = row
        res = _eliminate(self, X, y, best, step)
        self._store_path(res, n_features)
        self._store_selection(res, best)
        return self
