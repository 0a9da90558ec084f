"""Benchmark: foodvision.selection.SVMRFE vs a plain Gaussian SVM-RFE (eq. 5.20).

Run:  python benchmarks/bench_svmrfe.py [--repeats 3] [--n-samples 568] [--n-features 56]
      [--C 10] [--gamma 0.05|scale] [--eliminations K] [--no-all-samples]

Both run the backward elimination (step=1) on the same standardised synthetic
data (default 568 x 56, the size of the walnut training split) at ONE thread
(BLAS and OpenMP limited to 1), with ``SVC(C, gamma)``.  The plain peers are
what a user would write from eq. 5.20: refit the RBF SVC at every stage and,
for every surviving feature, recompute the reduced kernel K(-v) from scratch
(``rbf_kernel`` on the other features), either over all training samples or
over the support vectors only (the fairer peer; the goal ratio refers to it).
``--eliminations K`` times the first K eliminations only (e.g. 10 at 2000 x
56): K SVC fits and K rankings on both sides (SVMRFE through its private
``_eliminate(..., max_stages=K)``).  The script checks that the elimination orders
agree and prints the CPU-time ratios (best of --repeats), plus the share of the
SVC fits in SVMRFE's time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from sklearn.datasets import make_classification
from sklearn.metrics.pairwise import rbf_kernel
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from threadpoolctl import threadpool_limits

from foodvision.selection import SVMRFE
from foodvision.selection._svmrfe import _eliminate


def _gamma(gamma, Xs):
    return 1.0 / (Xs.shape[1] * Xs.var()) if gamma == "scale" else float(gamma)


def brute_force_rfe(X, y, C=1.0, gamma="scale", sv_only=False, n_elim=None, fit_times=None):
    """Eq. 5.20 literally: refit per stage, recompute every reduced kernel."""
    surviving = list(range(X.shape[1]))
    order = []
    n_elim = X.shape[1] - 1 if n_elim is None else n_elim
    while len(surviving) > 1 and len(order) < n_elim:
        Xs = X[:, surviving]
        g = _gamma(gamma, Xs)
        t0 = time.process_time()
        svc = SVC(C=C, kernel="rbf", gamma=g).fit(Xs, y)
        if fit_times is not None:
            fit_times.append(time.process_time() - t0)
        if sv_only:
            rows = svc.support_
            a = svc.dual_coef_[0]
        else:
            rows = np.arange(X.shape[0])
            a = np.zeros(X.shape[0])
            a[svc.support_] = svc.dual_coef_[0]
        Xr = Xs[rows]
        J = 0.5 * a @ rbf_kernel(Xr, gamma=g) @ a
        dj = np.empty(len(surviving))
        for i in range(len(surviving)):
            Xm = np.delete(Xr, i, axis=1)
            dj[i] = J - 0.5 * a @ rbf_kernel(Xm, gamma=g) @ a
        worst = int(np.argsort(dj, kind="stable")[0])
        order.append(surviving.pop(worst))
    if len(surviving) == 1:
        order.append(surviving[0])
    return np.asarray(order)


def svmrfe_order(X, y, C, gamma, n_elim=None):
    """SVMRFE's elimination order (all of it, or the first ``n_elim`` removals)."""
    est = SVMRFE(C=C, gamma=gamma, kernel="rbf", n_features_to_select=1, step=1)
    if n_elim is None or n_elim >= X.shape[1] - 1:
        return est.fit(X, y).elimination_order_
    return _eliminate(est, X, y, 1, 1, max_stages=n_elim)["order"]


def best_time(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--n-samples", type=int, default=568)
    ap.add_argument("--n-features", type=int, default=56)
    ap.add_argument("--C", type=float, default=10.0)
    ap.add_argument("--gamma", default="0.05", help="a float, or 'scale'")
    ap.add_argument("--eliminations", type=int, default=None,
                    help="time the first K eliminations only (default: all)")
    ap.add_argument("--no-all-samples", action="store_true",
                    help="skip the all-samples brute force (slow at 2000 samples)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    gamma = args.gamma if args.gamma == "scale" else float(args.gamma)

    X, y = make_classification(n_samples=args.n_samples, n_features=args.n_features,
                               n_informative=8, n_redundant=12, class_sep=1.0,
                               flip_y=0.02, random_state=args.seed)
    X = StandardScaler().fit_transform(X)
    k = args.eliminations

    with threadpool_limits(1):
        # warm up numba (compiled once, then cached on disk)
        SVMRFE(C=args.C, gamma=gamma).fit(X[:40, :5], y[:40])
        t_ours, order = best_time(lambda: svmrfe_order(X, y, args.C, gamma, k), args.repeats)
        fit_times = []
        t_sv, order_sv = best_time(
            lambda: brute_force_rfe(X, y, args.C, gamma, sv_only=True, n_elim=k,
                                    fit_times=fit_times), args.repeats)
        n_stages = len(fit_times) // args.repeats  # fits per run
        t_fits = min(sum(fit_times[r * n_stages:(r + 1) * n_stages])
                     for r in range(len(fit_times) // n_stages))
        if not args.no_all_samples:
            t_brute, order_brute = best_time(
                lambda: brute_force_rfe(X, y, args.C, gamma, n_elim=k), args.repeats)

    n = len(order_sv)
    what = "full elimination" if k is None else f"first {k} eliminations"
    print(f"data: {args.n_samples} x {args.n_features} standardised, C={args.C}, gamma={gamma}, "
          f"one thread, {what}; CPU seconds, best of {args.repeats}")
    print(f"SVMRFE                                  : {t_ours:8.3f} s")
    print(f"  of which the SVC fits (same fits as the plain peer): {t_fits:8.3f} s")
    print(f"plain eq. 5.20, support vectors only    : {t_sv:8.3f} s   "
          f"ratio {t_sv / t_ours:6.1f}x   same order: {np.array_equal(order[:n], order_sv)}")
    if not args.no_all_samples:
        print(f"plain eq. 5.20, all samples             : {t_brute:8.3f} s   "
              f"ratio {t_brute / t_ours:6.1f}x   same order: "
              f"{np.array_equal(order[:n], order_brute)}")
    print(f"removed first: {order[:min(n, 10)].tolist()}")


if __name__ == "__main__":
    main()
