"""Benchmark: foodvision.selection.SVMRFE vs a brute-force Gaussian SVM-RFE.

Run:  python benchmarks/bench_svmrfe.py [--repeats 3] [--n-samples 568] [--n-features 56]

Both run the full elimination (down to one feature, step=1) on the same
standardised data of the walnut training split's size (568 x 56).  The
brute-force peer is what a user would write from eq. 5.20: refit the SVC at every
stage and, for every surviving feature, recompute the reduced kernel K(-v) from
scratch over all training samples.  A second, fairer peer restricts the sums to
the support vectors but still recomputes every reduced kernel; its ratio is
printed too.  The script checks that the elimination orders agree and prints the
wall-time ratios (best of --repeats).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from sklearn.datasets import make_classification
from sklearn.metrics.pairwise import rbf_kernel
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from foodvision.selection import SVMRFE


def brute_force_rfe(X, y, C=1.0, sv_only=False):
    """Eq. 5.20 literally: refit per stage, recompute every reduced kernel."""
    surviving = list(range(X.shape[1]))
    order = []
    while len(surviving) > 1:
        Xs = X[:, surviving]
        gamma = 1.0 / (Xs.shape[1] * Xs.var())
        svc = SVC(C=C, kernel="rbf", gamma=gamma).fit(Xs, y)
        if sv_only:
            rows = svc.support_
            a = svc.dual_coef_[0]
        else:
            rows = np.arange(X.shape[0])
            a = np.zeros(X.shape[0])
            a[svc.support_] = svc.dual_coef_[0]
        Xr = Xs[rows]
        J = 0.5 * a @ rbf_kernel(Xr, gamma=gamma) @ a
        dj = np.empty(len(surviving))
        for i in range(len(surviving)):
            Xm = np.delete(Xr, i, axis=1)
            dj[i] = J - 0.5 * a @ rbf_kernel(Xm, gamma=gamma) @ a
        worst = int(np.argsort(dj, kind="stable")[0])
        order.append(surviving.pop(worst))
    order.append(surviving[0])
    return np.asarray(order)


def best_time(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--n-samples", type=int, default=568)
    ap.add_argument("--n-features", type=int, default=56)
    ap.add_argument("--C", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    X, y = make_classification(n_samples=args.n_samples, n_features=args.n_features,
                               n_informative=8, n_redundant=12, class_sep=1.0,
                               flip_y=0.02, random_state=args.seed)
    X = StandardScaler().fit_transform(X)

    # warm up numba (compiled once, then cached on disk)
    SVMRFE(C=args.C).fit(X[:40, :5], y[:40])

    est = SVMRFE(C=args.C, gamma="scale", kernel="rbf", n_features_to_select=6, step=1)
    t_ours, sel = best_time(lambda: est.fit(X, y), args.repeats)
    t_brute, order_brute = best_time(lambda: brute_force_rfe(X, y, args.C), args.repeats)
    t_sv, order_sv = best_time(lambda: brute_force_rfe(X, y, args.C, sv_only=True), args.repeats)

    n_sv = sel.path_estimators_[0].n_support_.sum()
    same = np.array_equal(sel.elimination_order_, order_brute)
    same_sv = np.array_equal(sel.elimination_order_, order_sv)
    agree = int(np.argmax(sel.elimination_order_ != order_brute)) if not same else len(order_brute)
    print(f"data: {args.n_samples} x {args.n_features} standardised, C={args.C}, gamma='scale', "
          f"{n_sv} support vectors at the first stage")
    print(f"SVMRFE (multiplicative update, SVs only) : {t_ours:8.3f} s")
    print(f"brute force eq. 5.20 (all samples)      : {t_brute:8.3f} s   "
          f"ratio {t_brute / t_ours:6.1f}x   same order: {same}"
          + ("" if same else f" (first {agree} removals agree)"))
    print(f"brute force, support vectors only       : {t_sv:8.3f} s   "
          f"ratio {t_sv / t_ours:6.1f}x   same order: {same_sv}")
    print(f"top-6: {sorted(sel.elimination_order_[-6:].tolist())}")


if __name__ == "__main__":
    main()
