"""Benchmark: the full evaluation protocol of section 5.5 (budget: <= 120 s on 2 cores).

    python benchmarks/bench_protocol.py [--trials 100] [--n-jobs 2] [--peer-trials 3] [--seed 0]
    python benchmarks/bench_protocol.py --sensitivity      # chapter 7: blur, illumination, small fragments

1. generates the default synthetic set (table 5.1: 851 fragments) in memory;
2. segments it and computes the 56 features once (timed);
3. times ``foodvision.walnut.protocol.run_trial`` against the plain protocol a user
   would write with scikit-learn (``GridSearchCV(make_pipeline(StandardScaler(),
   SVC()))`` per feature set, the same SVMRFE for the ranking, and the fig. 5.8
   curve by refitting a pipeline on each of the 56 nested subsets), on the same
   ``--peer-trials`` splits, one process; prints the ratio;
4. runs the full ``--trials`` protocol with ``--n-jobs`` workers and prints its wall
   time, with features, against the 120 s budget.

Wall times on a shared machine are noisy; the ratio of step 3 is measured in
the same process on the same splits.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def plain_trial(F, y, seed, n_top=6):
    """The straightforward scikit-learn composition of one trial (same splits, grids and outputs)."""
    from sklearn.model_selection import GridSearchCV, StratifiedKFold
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    from foodvision.selection import SVMRFE
    from foodvision.texture import FEATURE_FAMILIES, FEATURE_NAMES
    from foodvision.walnut.protocol import DEFAULT_C_GRID, DEFAULT_G_GRID, stratified_split

    rng = np.random.default_rng(seed)
    tr, te = stratified_split(y, 1 / 3, rng)

    def fit_eval(cols):
        k = len(cols)
        grid = {"svc__C": list(DEFAULT_C_GRID), "svc__gamma": [g / k for g in DEFAULT_G_GRID]}
        gs = GridSearchCV(make_pipeline(StandardScaler(), SVC()), grid,
                          cv=StratifiedKFold(3, shuffle=True, random_state=int(rng.integers(2**31))))
        gs.fit(F[np.ix_(tr, cols)], y[tr])
        return gs.score(F[np.ix_(te, cols)], y[te]), gs.best_params_["svc__C"]

    out = {}
    out["all"], C = fit_eval(list(range(F.shape[1])))
    sc = StandardScaler().fit(F[tr])
    rfe = SVMRFE(C=C, gamma="scale", n_features_to_select=n_top).fit(sc.transform(F[tr]), y[tr])
    order = rfe.elimination_order_[::-1]
    curve = []
    for k in range(1, F.shape[1] + 1):
        cols = np.sort(order[:k])
        p = make_pipeline(StandardScaler(), SVC(C=C, gamma="scale")).fit(F[np.ix_(tr, cols)], y[tr])
        curve.append((p.score(F[np.ix_(tr, cols)], y[tr]), p.score(F[np.ix_(te, cols)], y[te])))
    out["rfe"], _ = fit_eval(list(order[:n_top]))
    for fam, names in FEATURE_FAMILIES.items():
        out[fam], _ = fit_eval([FEATURE_NAMES.index(n) for n in names])
    return out, curve


def sensitivity(seed: int, n_jobs: int) -> None:
    """Chapter 7's open problems: a model trained on nominal images, tested on shifted ones."""
    from foodvision.sim.walnut import DEFAULT_COUNTS, GeneratorConfig
    from foodvision.walnut.dataset import synthesize
    from foodvision.walnut.model import train_model

    train = synthesize(seed)
    model = train_model(train.features(n_jobs=n_jobs), train.labels, n_features=6, seed=seed)
    model_all = train_model(train.features(n_jobs=n_jobs), train.labels, n_features=56, seed=seed)
    print(f"model trained on the nominal default set: {', '.join(model.feature_names)}")
    half = {k: v // 2 for k, v in DEFAULT_COUNTS.items()}
    cases = [("nominal", {}), ("motion blur 2 px", {"motion_blur_px": 2.0}),
             ("motion blur 5 px", {"motion_blur_px": 5.0}), ("motion blur 10 px", {"motion_blur_px": 10.0}),
             ("illumination 0.7", {"illumination": 0.7}), ("illumination 1.1", {"illumination": 1.1}),
             ("fragments 2-5 mm", {"min_size_mm": 2.0, "max_size_mm": 5.0}),
             ("difficulty 2", {"difficulty": 2.0})]
    print(f"{'test set (425 fragments, new seed)':<36} {'top-6 acc %':>11} {'shell %':>8} {'meat %':>8} "
          f"{'all-56 acc %':>12}")
    for name, kw in cases:
        ds = synthesize(seed + 1000, GeneratorConfig(counts=half, **kw))
        F = ds.features(n_jobs=n_jobs)
        y = ds.y
        p = model.predict_features(F)
        q = model_all.predict_features(F)
        print(f"{name:<36} {100 * np.mean(p == y):>11.2f} {100 * np.mean(p[y == 1] == 1):>8.2f} "
              f"{100 * np.mean(p[y == 0] == 0):>8.2f} {100 * np.mean(q == y):>12.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--n-jobs", type=int, default=2)
    ap.add_argument("--peer-trials", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sensitivity", action="store_true",
                    help="Instead: chapter 7's motion blur / illumination / small-fragment study.")
    args = ap.parse_args()
    if args.sensitivity:
        sensitivity(args.seed, args.n_jobs)
        return

    from foodvision.texture import FEATURE_NAMES
    from foodvision.walnut.dataset import synthesize
    from foodvision.walnut.protocol import ProtocolConfig, evaluate, run_trial

    t0 = time.perf_counter()
    ds = synthesize(args.seed)
    t_gen = time.perf_counter() - t0
    t1 = time.perf_counter()
    F = ds.features(n_jobs=args.n_jobs)
    y = ds.y
    t_feat = time.perf_counter() - t1
    print(f"generated {len(ds)} fragments in {t_gen:.1f} s; segmentation + 56 features in {t_feat:.1f} s "
          f"({1000 * t_feat / len(ds):.2f} ms/fragment, {args.n_jobs} workers)")

    seeds = np.random.SeedSequence(args.seed).spawn(args.peer_trials)
    cfg = ProtocolConfig()
    run_trial(F, y, seeds[0], cfg, FEATURE_NAMES)  # warm-up (imports)
    t = time.perf_counter()
    c = time.process_time()
    for s in seeds:
        run_trial(F, y, s, cfg, FEATURE_NAMES)
    ours = (time.perf_counter() - t) / len(seeds)
    ours_cpu = (time.process_time() - c) / len(seeds)
    t = time.perf_counter()
    for s in seeds:
        plain_trial(F, y, s)
    plain = (time.perf_counter() - t) / len(seeds)
    print(f"one trial, one process: foodvision {ours:.2f} s ({ours_cpu:.2f} s CPU), plain scikit-learn "
          f"composition {plain:.2f} s, ratio {plain / ours:.1f}x")

    t = time.perf_counter()
    res = evaluate(F, y, config=ProtocolConfig(n_trials=args.trials), seed=args.seed, n_jobs=args.n_jobs)
    t_prot = time.perf_counter() - t
    total = t_prot + t_feat
    import os

    load = os.getloadavg()[0]
    print(f"full protocol: {args.trials} trials with {args.n_jobs} workers in {t_prot:.1f} s; with features "
          f"{total:.1f} s (budget 120 s: {'met' if total <= 120 else 'NOT met'}; load average {load:.1f} on "
          f"{os.cpu_count()} cores)")
    print(f"  CPU-bound projection on {args.n_jobs} idle cores: {args.trials * ours_cpu / args.n_jobs + t_feat:.1f} s "
          f"({ours_cpu:.2f} s CPU per trial)")
    print(f"  SVM-RFE top 6: {100 * res['svm_rfe']['accuracy']['mean']:.2f} +- "
          f"{100 * res['svm_rfe']['accuracy']['std']:.2f} %, all 56: {100 * res['svm_all']['accuracy']['mean']:.2f}"
          f" +- {100 * res['svm_all']['accuracy']['std']:.2f} %")


if __name__ == "__main__":
    main()
