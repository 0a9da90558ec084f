"""Benchmark: CCD -> X-ray look-up tables (640 x 480) and sub-pixel lookups.

    python benchmarks/bench_lut.py [--full]

Times, in the same run:

1. ``build_ccd_xray_luts`` (one compiled numba pass),
2. the same maths through the camera classes' vectorised numpy methods
   (``build_ccd_xray_luts_numpy``),
3. the plain per-pixel Python loop a user would otherwise write (undistort,
   intersect the plane, project, path length with ``math``); on 1/10 of the
   rows by default, extrapolated x10 (``--full``: every row),

and ``CcdXrayLuts.lookup`` (bilinear, 4 tables) against
``scipy.ndimage.map_coordinates(order=1)`` once per table for 200 000 stripe
points.  Prints the ratios and checks the results agree.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.ndimage import map_coordinates

from foodvision.camera import build_ccd_xray_luts
from foodvision.camera._demo import demo_ccd, demo_xray
from foodvision.camera.lut import build_ccd_xray_luts_numpy


def best_of(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def plain_loop(ccd, xr, rows, w, hmin=0.0, hmax=60.0):
    """What one writes without vectorising: a Python loop over pixels."""
    s = ccd.sensor
    R, T = ccd.R, ccd.T
    S = xr.source_xy
    c, sn = math.cos(xr.theta), math.sin(xr.theta)
    out = np.full((len(rows), w, 2), np.nan)
    for ii, i in enumerate(rows):
        for j in range(w):
            xd = s.dpx * (j - ccd.cx) / s.sx
            yd = s.dpy * (i - ccd.cy)
            g = 1 + ccd.kappa1 * (xd * xd + yd * yd)
            d = np.array([xd * g, yd * g, ccd.f])
            den = d @ R[:, 2]
            if den == 0:
                continue
            lam = (R[:, 2] @ T) / den
            if lam <= 0:
                continue
            P = R.T @ (lam * d - T)
            if not (hmin <= -P[1] <= hmax):
                continue
            x = c * P[0] + sn * P[1] + xr.tx
            z = -sn * P[0] + c * P[1] + xr.ty
            if z <= 0 or P[1] <= S[1]:
                continue
            out[ii, j, 0] = xr.u0 - xr.f * x / z
            out[ii, j, 1] = (-P[1] / (P[1] - S[1])) * math.hypot(P[0] - S[0], P[1] - S[1])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="run the plain loop over every row")
    args = ap.parse_args()
    ccd, xr = demo_ccd(), demo_xray()
    h, w = 480, 640
    build_ccd_xray_luts(ccd, xr, image_shape=(h, w))  # compile (cached on disk afterwards)
    t_k, luts = best_of(lambda: build_ccd_xray_luts(ccd, xr, image_shape=(h, w)), 7)
    t_n, luts_np = best_of(lambda: build_ccd_xray_luts_numpy(ccd, xr, image_shape=(h, w)), 3)
    rows = np.arange(h) if args.full else np.arange(0, h, 10)
    t0 = time.perf_counter()
    ref = plain_loop(ccd, xr, rows, w)
    t_loop = (time.perf_counter() - t0) * (h / len(rows))
    # agreement
    sub = luts.position[rows]
    assert np.array_equal(np.isnan(sub), np.isnan(ref[..., 0]))
    dmax = float(np.nanmax(np.abs(sub - ref[..., 0])))
    dnp = float(np.nanmax(np.abs(luts.position - luts_np.position)))
    print(f"LUT build 640 x 480 ({luts.valid.mean() * 100:.1f} % valid pixels)")
    print(f"  numba kernel (build_ccd_xray_luts)   {t_k * 1e3:9.2f} ms")
    print(f"  numpy class methods                  {t_n * 1e3:9.2f} ms   ratio {t_n / t_k:6.1f}x")
    print(f"  plain per-pixel Python loop{'' if args.full else ' (x10)'}     {t_loop * 1e3:9.1f} ms   "
          f"ratio {t_loop / t_k:6.0f}x")
    print(f"  max |u' difference| kernel vs loop {dmax:.2e} px, kernel vs numpy {dnp:.2e} px")

    rng = np.random.default_rng(0)
    r_idx, c_idx = np.nonzero(luts.valid)
    pick = rng.integers(0, len(r_idx), 200_000)
    cols = c_idx[pick] + rng.uniform(-0.5, 0.5, pick.size)
    rws = r_idx[pick] + rng.uniform(-0.5, 0.5, pick.size)
    luts.lookup(cols[:10], rws[:10])
    t_l, v = best_of(lambda: luts.lookup(cols, rws), 5)
    tables = [luts.position, luts.path, luts.height, luts.x_w]
    t_m, vm = best_of(lambda: [map_coordinates(t, [rws, cols], order=1, mode="constant", cval=np.nan)
                               for t in tables], 3)
    both = np.isfinite(v["position"]) & np.isfinite(vm[0])
    diff = float(np.max(np.abs(v["position"][both] - vm[0][both])))
    print("Bilinear lookup, 200 000 sub-pixel points x 4 tables")
    print(f"  CcdXrayLuts.lookup (numba)           {t_l * 1e3:9.2f} ms")
    print(f"  scipy map_coordinates(order=1) x 4   {t_m * 1e3:9.2f} ms   ratio {t_m / t_l:6.1f}x")
    print(f"  max |difference| where both finite   {diff:.2e} px")


if __name__ == "__main__":
    main()
