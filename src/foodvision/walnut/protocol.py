"""The evaluation protocol of section 5.5: tables 5.3-5.5 and figure 5.8.

One *trial* (:func:`run_trial`), on a feature matrix ``F`` (n, 56) with labels
``y`` (1 = shell, 0 = meat):

1. a stratified random split, 2/3 training, 1/3 test (table 5.1);
2. standardisation with the training split's mean and std only (the text
   standardised the whole set first, a small leak; :func:`evaluate` reports the
   difference once, in ``standardisation_leak``);
3. C and gamma by stratified ``cv_folds``-fold cross-validation inside the
   training split over ``C_grid`` x ``g_grid`` with ``gamma = g / k`` for ``k``
   standardised features (``g = 1`` is scikit-learn's ``gamma="scale"``),
   separately for all 56 features, for each family, and for the SVM-RFE
   selection (the text does not say how C and sigma were chosen; docs/spec-notes.md);
4. SVM-RFE (:class:`foodvision.selection.SVMRFE`, eq. 5.20) on all 56 features
   with the C chosen for them and ``gamma="scale"`` at every stage (gamma = 1/k
   on standardised data), eliminated one feature at a time down to one.  The
   stage SVMs of this one elimination give the training and test accuracy
   against the number of features (fig. 5.8); its best ``n_top`` (6) features
   get their own CV of C and gamma and a final SVM (table 5.3, "SVM-RFE");
5. the same with all 56 features (table 5.3, "SVM") and with each family alone
   (table 5.4);
6. test accuracy, shell accuracy a/(a+c) and meat accuracy d/(b+d) (eq. 5.21,
   5.22; table 5.2), confusion matrices, the top-6 features (table 5.5), and the
   decision values of the test samples (shell-recall against meat-loss curve).

:func:`evaluate` runs ``n_trials`` trials, each seeded by its own child of
``SeedSequence(seed)``, so results do not depend on ``n_jobs``.  Features are
computed once per image by the caller and reused across trials.  Cross-validation
works on precomputed Gaussian kernels (one squared-distance matrix per feature
set and trial), which is why the 100 trials fit the time budget.

Accuracies are fractions in [0, 1] in every returned structure.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import sklearn
from sklearn.svm import SVC
from threadpoolctl import threadpool_limits

from foodvision._progress import Progress, report
from foodvision._validation import as_float_array
from foodvision.selection import SVMRFE
from foodvision.texture import FEATURE_FAMILIES, FEATURE_NAMES
from foodvision.walnut._kernels import PrecomputedSVC as _PrecomputedSVC
from foodvision.walnut._kernels import path_accuracy as _path_accuracy
from foodvision.walnut._kernels import sqdist as _sqdist
from foodvision.walnut._kernels import svc_decision as _svc_decision  # noqa: F401 (tests)
from foodvision.walnut.cv import (
    DEFAULT_C_GRID,
    DEFAULT_G_GRID,
    cv_select,
    stratified_split,
)
from foodvision.walnut.cv import stratified_folds as _folds  # noqa: F401 (tests)
from foodvision.walnut.labels import label_to_int
from foodvision.walnut.roc import roc_curve

__all__ = ["DEFAULT_C_GRID", "DEFAULT_G_GRID", "ProtocolConfig", "cv_select", "stratified_split", "run_trial",
           "evaluate", "summarise", "REFERENCE"]

#: The dissertation's published figures (percent), for reports.
REFERENCE: dict[str, Any] = {
    "svm_rfe": {"n_features": 6, "accuracy": (99.19, 0.45), "shell_accuracy": (99.01, 0.86),
                "meat_accuracy": (99.37, 0.58)},
    "svm_all": {"n_features": 56, "accuracy": (96.17, 0.98), "shell_accuracy": (92.51, 1.98),
                "meat_accuracy": (99.75, 0.39)},
    "families": {  # test error, shell accuracy, meat accuracy (table 5.4)
        "lbp_var": {"n_features": 21, "test_error": (1.47, 0.73), "shell_accuracy": (97.36, 1.40),
                    "meat_accuracy": (99.73, 0.38)},
        "gabor": {"n_features": 8, "test_error": (1.25, 0.51), "shell_accuracy": (98.77, 0.5),
                  "meat_accuracy": (98.73, 0.97)},
        "wavelet": {"n_features": 4, "test_error": (1.67, 0.7), "shell_accuracy": (98.21, 1.61),
                    "meat_accuracy": (98.45, 1.05)},
        "cs_glcm": {"n_features": 10, "test_error": (3.28, 0.8), "shell_accuracy": (96.96, 1.54),
                    "meat_accuracy": (96.49, 1.32)},
        "histogram": {"n_features": 13, "test_error": (4.22, 0.6), "shell_accuracy": (96.1, 1.57),
                      "meat_accuracy": (95.48, 2.05)},
    },
    "top6": ["lbp_3 (pattern 00000111)", "wavelet_L3", "gabor_mean_f32", "gabor_std_f32", "glcm_entropy_r1",
             "var_c10"],
}


@dataclass(frozen=True)
class ProtocolConfig:
    """Settings of the protocol (stored in the result).

    Parameters
    ----------
    n_trials : int
        Random splits (100 in the text).
    test_size : float
        Test fraction of each split (1/3).
    n_top : int
        Features kept by SVM-RFE (6).
    C_grid, g_grid : tuple of float
        CV grids; gamma = g / n_features.
    cv_folds : int
        Folds of the inner cross-validation.
    families : bool
        Also evaluate each feature family alone (table 5.4).
    """

    n_trials: int = 100
    test_size: float = 1.0 / 3.0
    n_top: int = 6
    C_grid: tuple[float, ...] = DEFAULT_C_GRID
    g_grid: tuple[float, ...] = DEFAULT_G_GRID
    cv_folds: int = 3
    families: bool = True

    def validate(self, n_features: int, counts: np.ndarray) -> None:
        """Check the settings against the data; raise ValueError naming the bad one.

        Parameters
        ----------
        n_features : int
            Columns of the feature matrix.
        counts : ndarray of int, shape (2,)
            Samples of meat (0) and shell (1).
        """
        if int(self.n_trials) != self.n_trials or self.n_trials < 1:
            raise ValueError(f"n_trials must be an integer >= 1, got {self.n_trials!r}")
        if not 0.0 < self.test_size < 1.0:
            raise ValueError(f"test_size must be in (0, 1), got {self.test_size!r}")
        if int(self.n_top) != self.n_top or not 1 <= self.n_top <= n_features:
            raise ValueError(f"n_top must be an integer in [1, {n_features}], got {self.n_top!r}")
        if not self.C_grid or any(c <= 0 for c in self.C_grid):
            raise ValueError(f"C_grid must be non-empty and positive, got {self.C_grid!r}")
        if not self.g_grid or any(g <= 0 for g in self.g_grid):
            raise ValueError(f"g_grid must be non-empty and positive, got {self.g_grid!r}")
        if int(self.cv_folds) != self.cv_folds or self.cv_folds < 2:
            raise ValueError(f"cv_folds must be an integer >= 2, got {self.cv_folds!r}")
        min_train = int(np.floor(counts.min() * (1 - self.test_size)))
        if min_train < self.cv_folds or counts.min() * self.test_size < 1:
            raise ValueError(f"too few samples: the smaller class has {int(counts.min())}, which leaves {min_train} "
                             f"for training, fewer than cv_folds={self.cv_folds} (or none for testing); "
                             "use a larger dataset")


def _metrics(y_true: np.ndarray, y_pred: np.ndarray) -> dict[str, Any]:
    a = int(((y_true == 1) & (y_pred == 1)).sum())   # shell classified as shell
    b = int(((y_true == 0) & (y_pred == 1)).sum())   # meat classified as shell
    c = int(((y_true == 1) & (y_pred == 0)).sum())   # shell classified as meat
    d = int(((y_true == 0) & (y_pred == 0)).sum())   # meat classified as meat
    n = a + b + c + d
    return {"accuracy": (a + d) / n, "shell_accuracy": a / max(a + c, 1), "meat_accuracy": d / max(b + d, 1),
            "confusion": [[a, b], [c, d]]}


def _fit_eval(Ztr: np.ndarray, ytr: np.ndarray, Zte: np.ndarray, yte: np.ndarray, cfg: ProtocolConfig,
              rng: np.random.Generator) -> tuple[dict[str, Any], np.ndarray]:
    """CV of C, g on the training split, final SVM, test metrics and decision values."""
    k = Ztr.shape[1]
    D = _sqdist(Ztr, Ztr)
    C, g, cv_acc = cv_select(Ztr, ytr, cfg.C_grid, cfg.g_grid, cfg.cv_folds, rng, D)
    gamma = g / k
    Ktr = np.exp(-gamma * D)
    m = _PrecomputedSVC(C).fit(Ktr, ytr)
    s = m.decision_function(np.exp(-gamma * _sqdist(Zte, Ztr)))
    out = _metrics(yte, (s > 0).astype(np.int64))
    out.update(C=C, g=g, cv_accuracy=cv_acc, train_accuracy=float(np.mean(m.predict(Ktr) == ytr)))
    return out, s


def run_trial(F: np.ndarray, y: np.ndarray, seed: np.random.SeedSequence | int, config: ProtocolConfig,
              feature_names: Sequence[str], families: dict[str, Sequence[str]] | None = None) -> dict[str, Any]:
    """One split of the protocol (see the module docstring).

    scikit-learn's per-call validation is switched off inside (inputs are
    validated once by :func:`evaluate`) and BLAS runs on one thread.

    Parameters
    ----------
    F : ndarray, shape (n, m)
        Raw features.
    y : ndarray of int, shape (n,)
        1 = shell, 0 = meat.
    seed : SeedSequence or int
        The trial's seed.
    config : ProtocolConfig
    feature_names : sequence of str, length m
    families : dict, optional
        Family -> names (default :data:`foodvision.texture.FEATURE_FAMILIES`).

    Returns
    -------
    dict
        ``svm_rfe``, ``svm_all``, ``families`` (metrics dicts), ``curve_train``
        and ``curve_test`` (arrays of length m, index k-1 = k features),
        ``top`` (indices of the best ``n_top``, best first), ``order``
        (elimination order, first eliminated first), ``test_index``,
        ``scores_rfe``, ``scores_all`` (test decision values), ``leak``.
    """
    # one BLAS thread: the matrices are small and trials run in parallel processes
    with threadpool_limits(1), sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
        return _run_trial(F, y, seed, config, feature_names, families)


def _run_trial(F: np.ndarray, y: np.ndarray, seed: np.random.SeedSequence | int, config: ProtocolConfig,
               feature_names: Sequence[str], families: dict[str, Sequence[str]] | None = None) -> dict[str, Any]:
    """The body of :func:`run_trial` (same parameters and result)."""
    rng = np.random.default_rng(seed)
    tr, te = stratified_split(y, config.test_size, rng)
    mu = F[tr].mean(0)
    sd = F[tr].std(0)
    sd[sd == 0] = 1.0
    Z = (F - mu) / sd
    Ztr, Zte, ytr, yte = Z[tr], Z[te], y[tr], y[te]
    res: dict[str, Any] = {"test_index": te}
    # all features
    res["svm_all"], res["scores_all"] = _fit_eval(Ztr, ytr, Zte, yte, config, rng)
    C_all = res["svm_all"]["C"]
    # the text's whole-set standardisation, same C and gamma: the size of the leak
    mu_w, sd_w = F.mean(0), F.std(0)
    sd_w[sd_w == 0] = 1.0
    Zw = (F - mu_w) / sd_w
    gam = res["svm_all"]["g"] / F.shape[1]
    mw = SVC(C=C_all, gamma=gam).fit(Zw[tr], ytr)
    res["leak"] = {"accuracy_whole_set_standardised": float(mw.score(Zw[te], yte)),
                   "accuracy_train_standardised": res["svm_all"]["accuracy"]}
    # SVM-RFE: one elimination run
    rfe = SVMRFE(C=C_all, gamma="scale", n_features_to_select=int(config.n_top), step=1).fit(Ztr, ytr)
    stages = np.asarray(rfe.path_n_features_)
    tr_acc, te_acc = _path_accuracy(rfe, Ztr, ytr, Zte, yte)
    m = F.shape[1]
    curve_tr = np.full(m, np.nan)
    curve_te = np.full(m, np.nan)
    curve_tr[stages - 1] = tr_acc
    curve_te[stages - 1] = te_acc
    res["curve_train"], res["curve_test"] = curve_tr, curve_te
    order = np.asarray(rfe.elimination_order_)
    top = order[::-1][: config.n_top].copy()
    res["order"], res["top"] = order, top
    res["svm_rfe"], res["scores_rfe"] = _fit_eval(Ztr[:, top], ytr, Zte[:, top], yte, config, rng)
    res["svm_rfe"]["C_rfe"] = C_all
    # families
    res["families"] = {}
    if config.families:
        if families is None:
            families = FEATURE_FAMILIES
        pos = {n: i for i, n in enumerate(feature_names)}
        for fam, names in families.items():
            idx = [pos[n] for n in names if n in pos]
            if idx:
                res["families"][fam] = _fit_eval(Ztr[:, idx], ytr, Zte[:, idx], yte, config, rng)[0]
    return res


def _ms(v: Sequence[float]) -> dict[str, float]:
    a = np.asarray(v, dtype=np.float64)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0}


def _method_summary(rows: list[dict[str, Any]], n_features: int) -> dict[str, Any]:
    out: dict[str, Any] = {"n_features": int(n_features)}
    for key in ("accuracy", "shell_accuracy", "meat_accuracy"):
        out[key] = _ms([r[key] for r in rows])
    out["test_error"] = _ms([1.0 - r["accuracy"] for r in rows])
    out["confusion"] = np.sum([r["confusion"] for r in rows], axis=0).astype(int).tolist()
    Cs, gs = [r["C"] for r in rows], [r["g"] for r in rows]
    out["hyperparameters"] = {"C": {str(c): Cs.count(c) for c in sorted(set(Cs))},
                              "g": {str(g): gs.count(g) for g in sorted(set(gs))}}
    return out


def _recall_loss_curve(scores: np.ndarray, labels: np.ndarray, n_points: int = 121) -> dict[str, Any]:
    """Shell recall against meat loss, pooled over trials (reject when score >= t).

    ``meat_loss`` is a grid (0 and log-spaced 1e-4..1); ``shell_recall[i]`` is
    the best recall of any threshold whose meat loss is <= ``meat_loss[i]``.
    """
    r = roc_curve(scores, labels)
    grid = np.r_[0.0, np.logspace(-4, 0, n_points - 1)]
    # r["meat_loss"] is non-decreasing along the thresholds, and so is the recall
    idx = np.searchsorted(r["meat_loss"], grid + 1e-12, side="right") - 1
    rec = r["shell_recall"][np.clip(idx, 0, None)]

    def loss_at(target: float) -> float:
        ok = np.flatnonzero(r["shell_recall"] >= target - 1e-12)
        return float(r["meat_loss"][ok[0]]) if ok.size else 1.0

    return {"meat_loss": grid.tolist(), "shell_recall": rec.tolist(),
            "at_zero": {"shell_recall": float(np.mean(scores[labels == 1] > 0)),
                        "meat_loss": float(np.mean(scores[labels == 0] > 0))},
            "meat_loss_at_shell_recall": {"0.99": loss_at(0.99), "0.995": loss_at(0.995), "0.999": loss_at(0.999)}}


def summarise(trials: list[dict[str, Any]], y: np.ndarray, feature_names: Sequence[str], config: ProtocolConfig,
              families: dict[str, Sequence[str]] | None = None) -> dict[str, Any]:
    """Aggregate trials into the tables (JSON-able dict; accuracies as fractions).

    Parameters
    ----------
    trials : list of dict
        Results of :func:`run_trial`.
    y : ndarray of int, shape (n,)
        Labels (1 = shell) of all samples (the trials hold test indices).
    feature_names : sequence of str
    config : ProtocolConfig
    families : dict, optional
        Family -> names (default :data:`foodvision.texture.FEATURE_FAMILIES`).

    Returns
    -------
    dict
        The keys of :func:`evaluate`'s result except ``seed``, ``n_samples``,
        ``n_shell``, ``n_meat`` and ``seconds``.
    """
    if families is None:
        families = FEATURE_FAMILIES
    fam_of = {n: f for f, names in families.items() for n in names}
    m = len(feature_names)
    out: dict[str, Any] = {"units": "fraction", "n_trials": len(trials), "config": asdict(config)}
    out["svm_rfe"] = _method_summary([t["svm_rfe"] for t in trials], config.n_top)
    out["svm_all"] = _method_summary([t["svm_all"] for t in trials], m)
    out["families"] = {}
    if trials and trials[0]["families"]:
        for fam in trials[0]["families"]:
            out["families"][fam] = _method_summary([t["families"][fam] for t in trials],
                                                   sum(1 for n in families[fam] if n in feature_names))
    ctr = np.array([t["curve_train"] for t in trials])
    cte = np.array([t["curve_test"] for t in trials])
    sd = (lambda a: a.std(0, ddof=1)) if len(trials) > 1 else (lambda a: np.zeros(a.shape[1]))
    out["curve"] = [{"k": k + 1, "train_mean": float(ctr[:, k].mean()), "train_std": float(sd(ctr)[k]),
                     "test_mean": float(cte[:, k].mean()), "test_std": float(sd(cte)[k])} for k in range(m)]
    # table 5.5: how often each feature / family is among the top n_top
    counts = np.zeros(m, dtype=int)
    rank_sum = np.zeros(m)
    pos_first = np.zeros((m, config.n_top), dtype=int)
    for t in trials:
        for r, i in enumerate(t["top"]):
            counts[i] += 1
            rank_sum[i] += r + 1
            pos_first[i, r] += 1
    order = sorted(range(m), key=lambda i: (-counts[i], rank_sum[i] / max(counts[i], 1), i))
    out["top_features"] = [{"name": feature_names[i], "family": fam_of.get(feature_names[i], ""),
                            "count": int(counts[i]), "mean_rank": float(rank_sum[i] / counts[i]),
                            "rank_counts": pos_first[i].tolist()} for i in order if counts[i] > 0]
    fam_counts = {f: 0 for f in families}
    for i in range(m):
        fam_counts[fam_of.get(feature_names[i], "")] = fam_counts.get(fam_of.get(feature_names[i], ""), 0) + \
            int(counts[i])
    out["top_families"] = {f: c for f, c in sorted(fam_counts.items(), key=lambda kv: -kv[1]) if f}
    # mean elimination rank of every feature (1 = kept longest)
    ranks = np.zeros(m)
    for t in trials:
        ranks[np.asarray(t["order"])] += np.arange(m, 0, -1)
    out["mean_rank"] = {feature_names[i]: float(ranks[i] / len(trials)) for i in range(m)}
    # pooled test decision values: shell recall against meat loss
    lab = np.concatenate([y[t["test_index"]] for t in trials])
    out["shell_recall_curve"] = {
        "svm_rfe": _recall_loss_curve(np.concatenate([t["scores_rfe"] for t in trials]), lab),
        "svm_all": _recall_loss_curve(np.concatenate([t["scores_all"] for t in trials]), lab),
    }
    lw = [t["leak"]["accuracy_whole_set_standardised"] for t in trials]
    lt = [t["leak"]["accuracy_train_standardised"] for t in trials]
    out["standardisation_leak"] = {"svm_all_accuracy_whole_set_standardised": _ms(lw),
                                   "svm_all_accuracy_train_standardised": _ms(lt),
                                   "difference_mean": float(np.mean(lw) - np.mean(lt))}
    return out


def _trial_task(seed: np.random.SeedSequence, F: np.ndarray, y: np.ndarray, config: ProtocolConfig,
                feature_names: Sequence[str], families: dict[str, Sequence[str]] | None) -> dict[str, Any]:
    """One trial as a cluster task, one BLAS thread (as a local worker)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return run_trial(F, y, seed, config, feature_names, families)


def evaluate(F: Any, labels: Any, *, config: ProtocolConfig | None = None, seed: int = 0, n_jobs: int = 1,
             feature_names: Sequence[str] | None = None, families: dict[str, Sequence[str]] | None = None,
             progress: Progress | None = None, keep_trials: bool = False,
             client: Any = None) -> dict[str, Any]:
    """Run the protocol of section 5.5 on precomputed features.

    Parameters
    ----------
    F : array-like, shape (n, m)
        Raw (unstandardised) features of every fragment, computed once.
    labels : array-like, shape (n,)
        ``"shell"``/``"meat"`` or 1/0.
    config : ProtocolConfig, optional
        Default: 100 trials, 2/3-1/3, top 6.
    seed : int
        Trial t uses child t of ``numpy.random.SeedSequence(seed)``.
    n_jobs : int
        Worker processes (joblib); the result does not depend on it.
    feature_names : sequence of str, optional
        Default :data:`foodvision.texture.FEATURE_NAMES`.
    families : dict, optional
        Default :data:`foodvision.texture.FEATURE_FAMILIES`.
    progress : callable, optional
        ``progress(done, total)`` after each finished trial, ``total`` =
        ``config.n_trials`` (:mod:`foodvision._progress`).
    keep_trials : bool
        Also return the raw per-trial results under ``"trials"`` (not JSON-able).
    client : distributed.Client, optional
        Run one trial per task on this Dask cluster (``F`` and ``y`` sent once to
        every worker); the result equals the local run with the same seed, value
        for value.  ``n_jobs`` is then ignored.

    Returns
    -------
    dict
        JSON-able summary: ``svm_rfe``, ``svm_all``, ``families`` (each
        ``{n_features, accuracy, shell_accuracy, meat_accuracy, test_error:
        {mean, std}, confusion [[a, b], [c, d]], hyperparameters}``),
        ``curve`` (one entry per k), ``top_features``, ``top_families``,
        ``shell_recall_curve``, ``standardisation_leak``, ``seconds``.

    References
    ----------
    Guyon, I., Weston, J., Barnhill, S., Vapnik, V. (2002). Gene selection for
    cancer classification using support vector machines. Machine Learning 46,
    389-422, doi:10.1023/A:1012487302797.
    """
    t0 = time.perf_counter()
    F = as_float_array(F, "F", ndim=2)
    y = label_to_int(labels)
    if F.shape[0] != y.shape[0]:
        raise ValueError(f"F has {F.shape[0]} rows but labels has {y.shape[0]}")
    feature_names = list(FEATURE_NAMES if feature_names is None else feature_names)
    if len(feature_names) != F.shape[1]:
        raise ValueError(f"F has {F.shape[1]} columns but feature_names has {len(feature_names)}")
    config = config or ProtocolConfig()
    counts = np.bincount(y, minlength=2)
    if counts.min() == 0:
        raise ValueError(f"labels must contain both classes, got {int(counts[0])} meat and {int(counts[1])} shell")
    config.validate(F.shape[1], counts)
    if int(n_jobs) != n_jobs or n_jobs == 0 or n_jobs < -1:
        raise ValueError(f"n_jobs must be a positive integer or -1, got {n_jobs!r}")
    seeds = np.random.SeedSequence(int(seed)).spawn(int(config.n_trials))
    trials: list[dict[str, Any]] = []
    if client is not None:
        from foodvision.cluster.tasks import map_ordered

        trials = map_ordered(client, _trial_task, seeds, shared=(F, y, config, feature_names, families),
                             progress=progress, key="protocol-trial")
    elif n_jobs == 1:
        for s in seeds:
            trials.append(run_trial(F, y, s, config, feature_names, families))
            report(progress, len(trials), len(seeds))
    else:
        from joblib import Parallel, delayed

        gen = Parallel(n_jobs=n_jobs, return_as="generator")(
            delayed(run_trial)(F, y, s, config, feature_names, families) for s in seeds)
        for r in gen:
            trials.append(r)
            report(progress, len(trials), len(seeds))
    out = summarise(trials, y, feature_names, config, families)
    out.update(seed=int(seed), n_samples=int(y.size), n_shell=int(counts[1]), n_meat=int(counts[0]),
               seconds=round(time.perf_counter() - t0, 3))
    if keep_trials:
        out["trials"] = trials
    return out
