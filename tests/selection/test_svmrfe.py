"""SVMRFE / SVMRFECV: recovery of eq. 5.20, agreement with scikit-learn's RFE, API laws."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.feature_selection import RFE
from sklearn.metrics.pairwise import rbf_kernel
from sklearn.model_selection import GridSearchCV, StratifiedKFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from sklearn.utils._param_validation import InvalidParameterError
from tolerances import TOL

from foodvision.selection import SVMRFE, SVMRFECV, resolve_gamma


def clear_ranking_data(seed, n=150, shifts=(3.0, 2.2, 1.6, 1.2, 0.9), n_noise=3):
    """Two classes; feature j shifted by +-shifts[j]/2 between the classes, then pure
    noise features, columns standardised.  Relevance decreases with the index."""
    rng = np.random.default_rng(seed)
    y = np.repeat([0, 1], n // 2)
    sign = 2.0 * y - 1.0
    informative = rng.standard_normal((n, len(shifts))) + 0.5 * sign[:, None] * np.asarray(shifts)
    X = np.hstack([informative, rng.standard_normal((n, n_noise))])
    return StandardScaler().fit_transform(X), y


def brute_force_order(X, y, C=1.0, gamma="scale", return_scores=False):
    """Eq. 5.20 by the book: refit at every stage, recompute every reduced kernel from
    scratch over ALL training samples (alphas of non-support vectors are zero)."""
    surviving = list(range(X.shape[1]))
    order, scores = [], []
    while len(surviving) > 1:
        Xs = X[:, surviving]
        g = 1.0 / (Xs.shape[1] * Xs.var()) if gamma == "scale" else gamma
        svc = SVC(C=C, gamma=g).fit(Xs, y)
        a = np.zeros(len(y))
        a[svc.support_] = svc.dual_coef_[0]
        J = 0.5 * a @ rbf_kernel(Xs, gamma=g) @ a
        dj = [J - 0.5 * a @ rbf_kernel(np.delete(Xs, i, axis=1), gamma=g) @ a
              for i in range(len(surviving))]
        worst = int(np.argsort(dj, kind="stable")[0])
        scores.append(dj[worst])
        order.append(surviving.pop(worst))
    if return_scores:
        return np.array(order + surviving), np.array(scores + [np.nan])
    return np.array(order + surviving)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("C,gamma", [(1.0, "scale"), (10.0, 0.2)])
def test_elimination_order_equals_brute_force(seed, C, gamma):
    X, y = clear_ranking_data(seed)
    sel = SVMRFE(C=C, gamma=gamma, n_features_to_select=2).fit(X, y)
    np.testing.assert_array_equal(sel.elimination_order_, brute_force_order(X, y, C, gamma))
    # and the ranking is the clear one: the kept pair comes from the three strongest
    assert set(np.flatnonzero(sel.support_)) <= {0, 1, 2}
    # the pure-noise features all go before the three strongest ones (the weakest
    # informative feature is nearly redundant given the strong ones and may mix in)
    assert {5, 6, 7} <= set(sel.elimination_order_[:4])


def test_elimination_scores_equal_brute_force_dj():
    X, y = clear_ranking_data(3)
    sel = SVMRFE(C=3.0).fit(X, y)
    order, scores = brute_force_order(X, y, C=3.0, return_scores=True)
    np.testing.assert_array_equal(sel.elimination_order_, order)
    scale = np.nanmax(np.abs(scores))
    np.testing.assert_allclose(sel.elimination_scores_, scores, rtol=0,
                               atol=TOL["selection.dj_rel"] * scale)


def test_linear_elimination_scores_are_half_w_squared():
    X, y = clear_ranking_data(4)
    sel = SVMRFE(kernel="linear").fit(X, y)
    for i, svc in enumerate(sel.path_estimators_[:-1]):
        k = sel.path_n_features_[i]
        cols = np.flatnonzero(sel.path_support(int(k)))
        v = sel.elimination_order_[i]
        w = svc.coef_[0, np.searchsorted(cols, v)]
        assert sel.elimination_scores_[i] == pytest.approx(0.5 * w * w, rel=TOL["selection.dj_rel"])


@pytest.mark.parametrize("n_features_to_select", [1, 3, 0.5])
@pytest.mark.parametrize("step", [1, 2, 0.3])
@pytest.mark.parametrize("n_classes", [2, 3])
def test_linear_kernel_ranking_equals_sklearn_rfe(n_features_to_select, step, n_classes):
    rng = np.random.default_rng(7 + n_classes)
    n = 120
    y = np.arange(n) % n_classes
    X = rng.standard_normal((n, 9))
    X[:, :4] += np.outer(y, [1.5, -1.0, 0.6, 0.3])
    X = StandardScaler().fit_transform(X)
    ours = SVMRFE(kernel="linear", C=0.5, n_features_to_select=n_features_to_select, step=step)
    ours.fit(X, y)
    ref = RFE(SVC(kernel="linear", C=0.5), n_features_to_select=n_features_to_select, step=step)
    ref.fit(X, y)
    np.testing.assert_array_equal(ours.ranking_, ref.ranking_)
    np.testing.assert_array_equal(ours.support_, ref.support_)
    np.testing.assert_array_equal(ours.predict(X), ref.predict(X))


def test_linear_full_ranking_equals_rfe_to_one_feature():
    X, y = clear_ranking_data(4)
    ours = SVMRFE(kernel="linear", n_features_to_select=3).fit(X, y)
    ref = RFE(SVC(kernel="linear"), n_features_to_select=1).fit(X, y)
    np.testing.assert_array_equal(ours.full_ranking_, ref.ranking_)


def test_fitted_attributes_are_consistent():
    X, y = clear_ranking_data(5)
    n = X.shape[1]
    sel = SVMRFE(n_features_to_select=3).fit(X, y)
    assert sorted(sel.elimination_order_) == list(range(n))
    assert sorted(sel.full_ranking_) == list(range(1, n + 1))
    np.testing.assert_array_equal(sel.full_ranking_[sel.elimination_order_], np.arange(n, 0, -1))
    np.testing.assert_array_equal(sel.get_support(), sel.support_)
    np.testing.assert_array_equal(sel.path_support(3), sel.support_)
    assert sel.n_features_ == 3 == sel.estimator_.n_features_in_
    # sklearn ranking: selected = 1, the others 2.. in reverse removal order
    assert np.all(sel.ranking_[sel.support_] == 1)
    np.testing.assert_array_equal(sel.ranking_[sel.elimination_order_[: n - 3]], np.arange(n - 2, 1, -1))
    np.testing.assert_array_equal(sel.path_n_features_, np.arange(n, 0, -1))
    assert np.isnan(sel.elimination_scores_[-1])
    assert np.all(np.isfinite(sel.elimination_scores_[:-1]))
    assert sel.transform(X).shape == (len(X), 3)
    np.testing.assert_array_equal(sel.transform(X), X[:, sel.support_])
    np.testing.assert_array_equal(sel.classes_, [0, 1])


def test_gamma_scale_is_evaluated_on_the_current_subset():
    X, y = clear_ranking_data(6)
    X[:, 2] *= 3.0  # make the subset variance differ between stages
    sel = SVMRFE(n_features_to_select=2).fit(X, y)
    for k, g, svc in zip(sel.path_n_features_, sel.path_gamma_, sel.path_estimators_):
        Xk = X[:, sel.path_support(int(k))]
        assert g == pytest.approx(1.0 / (k * Xk.var()), rel=1e-12)
        # each stage SVM is SVC(gamma="scale") fitted on its subset
        ref = SVC(gamma="scale").fit(Xk, y)
        np.testing.assert_allclose(svc.decision_function(Xk), ref.decision_function(Xk),
                                   atol=TOL["selection.decision_abs"])
    assert sel.gamma_ == sel.path_gamma_[list(sel.path_n_features_).index(2)]


def test_path_score_equals_refits_on_held_out_data():
    X, y = clear_ranking_data(7, n=200)
    tr, te = np.arange(0, 200, 2), np.arange(1, 200, 2)
    sel = SVMRFE(C=2.0, n_features_to_select=4).fit(X[tr], y[tr])
    scores = sel.path_score(X[te], y[te])
    assert scores.shape == sel.path_n_features_.shape
    for k, s in zip(sel.path_n_features_, scores):
        m = sel.path_support(int(k))
        ref = SVC(C=2.0).fit(X[tr][:, m], y[tr]).score(X[te][:, m], y[te])
        assert s == ref
    assert sel.score(X[te], y[te]) == scores[list(sel.path_n_features_).index(4)]


@settings(max_examples=8, deadline=None)
@given(perm_seed=st.integers(0, 2**32 - 1), data_seed=st.integers(0, 3))
def test_order_is_equivariant_to_column_permutation(perm_seed, data_seed):
    X, y = clear_ranking_data(data_seed, n=100)
    perm = np.random.default_rng(perm_seed).permutation(X.shape[1])
    a = SVMRFE(n_features_to_select=2).fit(X, y)
    b = SVMRFE(n_features_to_select=2).fit(X[:, perm], y)
    # feature perm[i] of X is column i of X[:, perm]
    np.testing.assert_array_equal(perm[b.elimination_order_], a.elimination_order_)


def test_order_is_invariant_to_relabelling_classes():
    X, y = clear_ranking_data(8)
    a = SVMRFE().fit(X, y)
    b = SVMRFE().fit(X, np.where(y == 1, "shell", "meat"))
    np.testing.assert_array_equal(a.elimination_order_, b.elimination_order_)
    assert set(b.predict(X)) <= {"shell", "meat"}


def test_step_fraction_and_batches():
    X, y = clear_ranking_data(9, n_noise=7)  # 12 features
    sel = SVMRFE(step=0.25, n_features_to_select=2).fit(X, y)  # 3 per stage
    np.testing.assert_array_equal(sel.path_n_features_, [12, 9, 6, 3, 2, 1])
    np.testing.assert_array_equal(np.sort(sel.ranking_), np.sort([5] * 3 + [4] * 3 + [3] * 3 + [2] + [1] * 2))


def test_multiclass_and_fixed_gamma():
    rng = np.random.default_rng(10)
    y = np.arange(150) % 3
    X = rng.standard_normal((150, 6))
    X[:, 0] += 2.0 * y
    X[:, 1] += 2.0 * (y == 1)
    for gamma in ["auto", 0.3]:
        sel = SVMRFE(gamma=gamma, n_features_to_select=2).fit(X, y)
        assert set(np.flatnonzero(sel.support_)) == {0, 1}
        assert sel.decision_function(X).shape == (150, 3)
    assert sel.gamma_ == 0.3


def test_svmrfecv_scores_match_explicit_refits():
    X, y = clear_ranking_data(11, n=120)
    cv = StratifiedKFold(3, shuffle=True, random_state=0)
    sel = SVMRFECV(cv=cv, min_features_to_select=2).fit(X, y)
    res = sel.cv_results_
    np.testing.assert_array_equal(res["n_features"], np.arange(2, X.shape[1] + 1))
    for idx in [0, 3]:  # check two numbers of features against independent fits
        k = int(res["n_features"][idx])
        scores = [SVMRFE(n_features_to_select=k).fit(X[tr], y[tr]).score(X[te], y[te])
                  for tr, te in cv.split(X, y)]
        assert res["mean_test_score"][idx] == pytest.approx(np.mean(scores), abs=1e-12)
    best = res["n_features"][np.flatnonzero(res["mean_test_score"] == res["mean_test_score"].max())[0]]
    assert sel.n_features_ == best == sel.support_.sum()
    assert {"split0_test_score", "split2_test_score", "std_test_score"} <= set(res)


def test_works_in_pipeline_and_grid_search():
    X, y = clear_ranking_data(12, n=90)
    pipe = make_pipeline(StandardScaler(), SVMRFE(n_features_to_select=3))
    gs = GridSearchCV(pipe, {"svmrfe__C": [0.5, 5.0]}, cv=3).fit(X, y)
    assert gs.best_estimator_[-1].n_features_ == 3
    assert 0.0 <= gs.score(X, y) <= 1.0


def test_verbose_prints_each_stage(capsys):
    X, y = clear_ranking_data(13, n=60)
    SVMRFE(verbose=1).fit(X, y)
    assert capsys.readouterr().out.count("SVMRFE: fitting SVC with") == X.shape[1]


@pytest.mark.parametrize("params,match", [
    ({"C": -1.0}, "'C' parameter"),
    ({"C": 0}, "'C' parameter"),
    ({"gamma": "sigma"}, "'gamma' parameter"),
    ({"gamma": -0.1}, "'gamma' parameter"),
    ({"kernel": "poly"}, "'kernel' parameter"),
    ({"step": 0}, "'step' parameter"),
    ({"step": 1.5}, "'step' parameter"),
    ({"n_features_to_select": 0}, "'n_features_to_select' parameter"),
    ({"n_features_to_select": 1.5}, "'n_features_to_select' parameter"),
    ({"class_weight": "even"}, "'class_weight' parameter"),
])
def test_bad_parameters_raise_invalid_parameter_error(params, match):
    X, y = clear_ranking_data(0, n=40)
    with pytest.raises(InvalidParameterError, match=match):
        SVMRFE(**params).fit(X, y)


def test_bad_inputs_raise_sklearn_style_errors():
    import scipy.sparse as sp

    X, y = clear_ranking_data(0, n=40)
    with pytest.raises(ValueError, match="n_features_to_select=20 is larger"):
        SVMRFE(n_features_to_select=20).fit(X, y)
    with pytest.raises(ValueError, match="min_features_to_select=9 is larger"):
        SVMRFECV(min_features_to_select=9).fit(X, y)
    Xn = X.copy()
    Xn[3, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        SVMRFE().fit(Xn, y)
    with pytest.raises(TypeError, match="[Ss]parse"):
        SVMRFE().fit(sp.csr_matrix(X), y)
    with pytest.raises(ValueError, match="Unknown label type"):
        SVMRFE().fit(X, np.linspace(0, 1, len(y)))
    with pytest.raises(ValueError, match="class"):
        SVMRFE().fit(X, np.zeros(len(y)))
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        SVMRFE().fit(X, y[:-1])
    sel = SVMRFE().fit(X, y)
    with pytest.raises(ValueError, match="features"):
        sel.predict(X[:, :-1])
    with pytest.raises(ValueError, match="n_features must be an int"):
        sel.path_support(0)
    with pytest.raises(ValueError, match="y must have shape"):
        sel.path_score(X, y[:-1])


@pytest.mark.parametrize("param", ["scale", "auto", 0.37])
def test_resolve_gamma_gives_the_svc_the_same_kernel(param):
    """An SVC fitted with the resolved number equals one fitted with the parameter itself."""
    rng = np.random.default_rng(4)
    X = rng.normal(0, 3.0, (40, 5))
    y = (X[:, 0] + 0.3 * rng.normal(size=40) > 0).astype(int)
    a = SVC(gamma=param).fit(X, y)
    b = SVC(gamma=resolve_gamma(param, X)).fit(X, y)
    np.testing.assert_array_equal(a.decision_function(X), b.decision_function(X))
    with pytest.raises(ValueError, match="gamma must be"):
        resolve_gamma("wide", X)
    with pytest.raises(ValueError, match="gamma must be"):
        resolve_gamma(-1.0, X)
    with pytest.raises(ValueError, match="X must be 2-D"):
        resolve_gamma("scale", X[0])
    assert resolve_gamma("scale", np.ones((4, 2))) == 1.0
