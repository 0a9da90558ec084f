"""The evaluation protocol of section 5.5."""

import numpy as np
import pytest
from _walnut_fixtures import blobs, small_features
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.svm import SVC
from tolerances import TOL

from foodvision.selection import SVMRFE
from foodvision.texture import FEATURE_FAMILIES, FEATURE_NAMES
from foodvision.walnut import protocol as P

FAST = P.ProtocolConfig(n_trials=2, C_grid=(1.0, 10.0), g_grid=(0.5, 1.0))


@settings(max_examples=40, deadline=None)
@given(n0=st.integers(3, 60), n1=st.integers(3, 60), seed=st.integers(0, 2**31))
def test_split_is_stratified_and_disjoint(n0, n1, seed):
    y = np.r_[np.zeros(n0, int), np.ones(n1, int)]
    tr, te = P.stratified_split(y, 1 / 3, np.random.default_rng(seed))
    assert np.intersect1d(tr, te).size == 0 and tr.size + te.size == y.size
    assert (y[te] == 0).sum() == round(n0 / 3) and (y[te] == 1).sum() == round(n1 / 3)


def test_metrics_follow_table_5_2():
    y = np.array([1, 1, 1, 1, 0, 0, 0])
    p = np.array([1, 1, 1, 0, 0, 0, 1])
    m = P._metrics(y, p)
    assert m["confusion"] == [[3, 1], [1, 2]]   # [[a, b], [c, d]]
    assert m["shell_accuracy"] == 3 / 4 and m["meat_accuracy"] == 2 / 3 and m["accuracy"] == 5 / 7


def test_cv_select_equals_a_plain_grid_search():
    """The precomputed-kernel CV gives the accuracies of plain RBF SVCs on the same folds."""
    X, y = blobs(45, 5, 2, seed=1)
    Cs, gs = (0.1, 1.0, 10.0), (0.3, 1.0, 3.0)
    C, g, acc = P.cv_select(X, y, Cs, gs, 3, np.random.default_rng(7))
    folds = P._folds(y, 3, np.random.default_rng(7))
    table = {}
    for gg in gs:
        for cc in Cs:
            correct = 0
            for te in folds:
                tr = np.setdiff1d(np.arange(y.size), te)
                m = SVC(C=cc, gamma=gg / X.shape[1]).fit(X[tr], y[tr])
                correct += int((m.predict(X[te]) == y[te]).sum())
            table[(cc, gg)] = correct / y.size
    assert acc == max(table.values()) == table[(C, g)]


def test_numpy_decision_equals_svc():
    X, y = blobs(30, 5, 2)
    svc = SVC(C=3.0, gamma=0.3).fit(X, y)
    assert np.abs(P._svc_decision(svc, X) - svc.decision_function(X)).max() < TOL["walnut.decision_abs"]


@pytest.mark.parametrize("first", [0, 1])
def test_precomputed_svc_equals_scikit_learn(first):
    X, y = blobs(30, 4, 1, seed=5)
    order = np.argsort(y != first, kind="stable")   # libsvm numbers classes by first appearance
    X, y = X[order], y[order]
    K = np.exp(-0.2 * P._sqdist(X, X))
    Kt = np.exp(-0.2 * P._sqdist(X[::3] + 0.1, X))
    ref = SVC(kernel="precomputed", C=2.0).fit(K, y)
    ours = P._PrecomputedSVC(2.0).fit(K, y)
    assert np.array_equal(np.sort(ours.support_), np.sort(ref.support_))
    assert np.abs(ours.decision_function(Kt) - ref.decision_function(Kt)).max() < TOL["walnut.decision_abs"]
    assert np.array_equal(ours.predict(Kt), ref.predict(Kt))


def test_path_accuracy_equals_path_score():
    X, y = blobs(40, 7, 2, seed=3)
    rfe = SVMRFE(C=10.0, n_features_to_select=2).fit(X[:60], y[:60])
    tr, te = P._path_accuracy(rfe, X[:60], y[:60], X[60:], y[60:])
    assert np.array_equal(tr, rfe.path_score(X[:60], y[:60]))
    assert np.array_equal(te, rfe.path_score(X[60:], y[60:]))


def test_recovers_the_informative_features():
    X, y = blobs(60, 10, 2, seed=2)
    names = [f"f{i}" for i in range(10)]
    fams = {"good": ("f0", "f1"), "noise": tuple(names[2:])}
    r = P.evaluate(X, y, config=P.ProtocolConfig(n_trials=3, n_top=2), seed=0, feature_names=names,
                   families=fams)
    assert {t["name"] for t in r["top_features"][:2]} == {"f0", "f1"}
    assert r["top_features"][0]["count"] == 3
    assert r["families"]["good"]["accuracy"]["mean"] > r["families"]["noise"]["accuracy"]["mean"]
    assert r["top_families"]["good"] == 6


def test_standardisation_uses_the_training_split_only():
    """Changing test samples' features must not change anything learned in a trial."""
    F, y = small_features()
    a = P.run_trial(F, y, 11, FAST, FEATURE_NAMES)
    G = F.copy()
    G[a["test_index"]] *= 1000.0
    b = P.run_trial(G, y, 11, FAST, FEATURE_NAMES)
    assert np.array_equal(a["order"], b["order"])
    assert np.array_equal(a["curve_train"], b["curve_train"])
    for key in ("svm_all", "svm_rfe"):
        assert a[key]["C"] == b[key]["C"] and a[key]["g"] == b[key]["g"]
        assert a[key]["cv_accuracy"] == b[key]["cv_accuracy"]


def test_results_do_not_depend_on_n_jobs_and_trials_are_seeded():
    F, y = small_features()
    r1 = P.evaluate(F, y, config=FAST, seed=4, n_jobs=1, keep_trials=True)
    r2 = P.evaluate(F, y, config=FAST, seed=4, n_jobs=2, keep_trials=True)
    for r in (r1, r2):
        r.pop("seconds")
    t1 = r1.pop("trials")
    r2.pop("trials")
    assert r1 == r2
    r3 = P.evaluate(F, y, config=P.ProtocolConfig(**{**FAST.__dict__, "n_trials": 3}), seed=4, keep_trials=True)
    assert np.array_equal(r3["trials"][1]["order"], t1[1]["order"])   # trial t's seed is child t


def test_output_keys_of_the_protocol():
    F, y = small_features()
    r = P.evaluate(F, y, config=FAST, seed=0)
    for key in ("svm_rfe", "svm_all"):
        assert set(r[key]) >= {"n_features", "accuracy", "shell_accuracy", "meat_accuracy"}
        assert set(r[key]["accuracy"]) == {"mean", "std"}
    assert set(r["families"]) == set(FEATURE_FAMILIES)
    assert len(r["curve"]) == 56 and [c["k"] for c in r["curve"]] == list(range(1, 57))
    assert set(r["curve"][0]) == {"k", "train_mean", "train_std", "test_mean", "test_std"}
    assert r["top_features"] and r["svm_rfe"]["n_features"] == 6 and r["svm_all"]["n_features"] == 56
    cur = r["shell_recall_curve"]["svm_rfe"]
    assert np.all(np.diff(cur["shell_recall"]) >= 0) and np.all(np.diff(cur["meat_loss"]) >= 0)
    import json
    json.dumps(r, allow_nan=False)


@pytest.mark.parametrize("kwargs, match", [
    ({"config": P.ProtocolConfig(n_trials=0)}, "n_trials"),
    ({"config": P.ProtocolConfig(n_top=99)}, "n_top"),
    ({"config": P.ProtocolConfig(test_size=1.5)}, "test_size"),
    ({"n_jobs": 0}, "n_jobs"),
])
def test_bad_parameters(kwargs, match):
    F, y = small_features()
    with pytest.raises(ValueError, match=match):
        P.evaluate(F, y, **kwargs)


def test_bad_inputs():
    F, y = small_features()
    with pytest.raises(ValueError, match="rows"):
        P.evaluate(F[:-1], y)
    with pytest.raises(ValueError, match="both classes"):
        P.evaluate(F, np.zeros_like(y))
    with pytest.raises(ValueError, match="too few"):
        P.evaluate(F[:8], np.r_[np.zeros(4, int), np.ones(4, int)])
    with pytest.raises(ValueError, match="non-finite"):
        G = F.copy()
        G[0, 0] = np.nan
        P.evaluate(G, y)


def test_split_sizes_of_table_5_1():
    y = np.r_[np.ones(421, int), np.zeros(430, int)]
    tr, te = P.stratified_split(y, 1 / 3, np.random.default_rng(0))
    assert (y[tr] == 1).sum() == 281 and (y[te] == 1).sum() == 140
    assert (y[tr] == 0).sum() == 287 and (y[te] == 0).sum() == 143


@settings(max_examples=40, deadline=None)
@given(scores=st.lists(st.integers(-5, 5), min_size=4, max_size=40), seed=st.integers(0, 1000))
def test_roc_equals_brute_force(scores, seed):
    from foodvision.walnut.roc import roc_curve as _roc

    s = np.asarray(scores, float)
    y = np.random.default_rng(seed).integers(0, 2, s.size)
    y[0], y[1] = 0, 1
    r = _roc(s, y)
    for t, rec, loss in zip(r["threshold"], r["shell_recall"], r["meat_loss"]):
        rej = s >= t
        assert rec == rej[y == 1].mean() and loss == rej[y == 0].mean()
    assert set(np.unique(s)) <= set(r["threshold"][1:])
    cur = P._recall_loss_curve(s, y)
    for loss, rec in zip(cur["meat_loss"], cur["shell_recall"]):
        ok = [rej_rec for t in np.r_[np.inf, np.unique(s)]
              for rej_rec in [(s[y == 1] >= t).mean()] if (s[y == 0] >= t).mean() <= loss + 1e-12]
        assert rec == max(ok)
