"""Throughput of the real-time walnut sorter against the plain scikit-image composition.

Run:  python benchmarks/bench_sorter.py [--seconds 4] [--seed 0] [--n-plain 150]

Measures, in the same run, on the default simulated line (200 fragments/s, 1 m/s,
1500-pixel lines):

1. the sorter end to end (streaming segmentation and stitching, hole filling,
   touching-fragment split, the default model's selected features, compiled
   SVM decision, ejection scheduling, audit log) on pre-rendered blocks: the
   simulator's rendering time is not included;
2. the plain composition a user would otherwise write: the 56 features of
   section 5.3 per fragment with scikit-image (``local_binary_pattern``),
   PyWavelets (``wavedec2``), SciPy (``fftconvolve``, ``stats``) and NumPy
   (co-occurrence counting with ``np.add.at``), on the same fragment crops;
3. the segmentation stage alone against ``skimage.measure.label`` +
   ``regionprops`` on the same blocks.

4. the CLI's own loop (:func:`foodvision.sorter.simulate.simulate_sort`, what
   ``foodvision walnut sort --simulate`` runs: sorter, valves, accounting,
   audit log) over ``--loop-seconds`` of belt, in both ways of keeping the
   rendering off the critical path: pre-rendered blocks (``render="prerender"``)
   and a producer process (``render="process"``); fragments over the loop's
   wall time, and its ratio to the plain composition timed right after it
   (goal: >= 2,500 fragments/s, about 33x).

Prints fragments/s of each, the ratio (goal: >= 25), and the realtime factor
(goal: >= 2).  Wall times on a shared machine are noisy; the ratio is what counts.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


# --------------------------------------------------------------------------- the plain peer
def _plain_features(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The 56 features written plainly with scikit-image / PyWavelets / SciPy / NumPy."""
    import pywt
    from scipy import ndimage as ndi
    from scipy import stats
    from scipy.signal import fftconvolve
    from skimage.feature import local_binary_pattern

    f = img.astype(np.float64)
    interior = ndi.binary_erosion(mask, np.ones((3, 3)), border_value=0)
    # LBP riu2 (skimage's "uniform" is the riu2 mapping, on an interpolated circle) and VAR
    lbp = local_binary_pattern(img, 8, 1, method="uniform")
    h_lbp = np.bincount(lbp[interior].astype(int), minlength=10)[:10] / interior.sum()
    var = local_binary_pattern(img, 8, 1, method="var")
    v = np.nan_to_num(var[interior])
    var_c = np.percentile(v, np.arange(1, 12) * 100 / 12)
    # circular Gabor at 4 frequencies, background at the foreground mean
    mean = f[mask].mean()
    g = np.where(mask, f, mean)
    gab = []
    for F in np.sqrt(2) * np.array([1 / 4, 1 / 8, 1 / 16, 1 / 32]):
        sigma = 0.5622 / F
        r = int(np.ceil(3 * sigma))
        y, x = np.mgrid[-r:r + 1, -r:r + 1]
        k = np.exp(-(x ** 2 + y ** 2) / (2 * sigma ** 2)) * np.exp(2j * np.pi * F * np.sqrt(x ** 2 + y ** 2))
        k /= 2 * np.pi * sigma ** 2
        mag = np.abs(fftconvolve(g, k, mode="same"))[mask]
        gab += [mag.mean(), mag.std()]
    # wavelet band energies (3 levels, Haar)
    c = pywt.wavedec2(g - mean, "haar", level=3)
    e = [np.sum(c[0] ** 2)] + [sum(np.sum(b ** 2) for b in c[k]) for k in (3, 2, 1)]
    wav = np.array(e) / max(sum(e), 1e-12)
    # CS-GLCM r = 1, 2 (chessboard rings), 16 levels
    q = (img // 16).astype(int)
    glcm = []
    for rr in (1, 2):
        C = np.zeros((16, 16))
        H, W = img.shape
        for dy in range(-rr, rr + 1):
            for dx in range(-rr, rr + 1):
                if max(abs(dy), abs(dx)) != rr:
                    continue
                a = mask[max(0, -dy):H - max(0, dy), max(0, -dx):W - max(0, dx)]
                b = mask[max(0, dy):H - max(0, -dy) or None, max(0, dx):W - max(0, -dx) or None]
                qa = q[max(0, -dy):H - max(0, dy), max(0, -dx):W - max(0, dx)]
                qb = q[max(0, dy):H - max(0, -dy) or None, max(0, dx):W - max(0, -dx) or None]
                ok = a & b
                np.add.at(C, (qa[ok], qb[ok]), 1)
        P = C / max(C.sum(), 1)
        i, j = np.mgrid[0:16, 0:16]
        mu, sd = q[mask].mean(), q[mask].std()
        nz = P[P > 0]
        glcm += [-(nz * np.log2(nz)).sum(), (P ** 2).sum(), (P * (i - j) ** 2).sum(), (P / (1 + np.abs(i - j))).sum(),
                 (P * (i - mu) * (j - mu)).sum() / max(sd ** 2, 1e-12)]
    # histogram family
    vals = img[mask]
    hb = np.histogram(vals, bins=7, range=(0, 256))[0] / vals.size
    nh = np.bincount(vals, minlength=256) / vals.size
    nzh = nh[nh > 0]
    hist = list(hb) + [vals.mean(), vals.var(), -(nzh * np.log2(nzh)).sum(), (nh ** 2).sum(), stats.skew(vals),
                       stats.kurtosis(vals)]
    return np.array(list(h_lbp) + list(var_c) + gab + list(wav) + glcm + hist)


def _plain_segmentation(blocks):
    from skimage.measure import label, regionprops

    n = 0
    for b in blocks:
        fg = b.image < 0.9 * np.percentile(b.image, 90)
        for rp in regionprops(label(fg, connectivity=2)):
            if rp.area >= 12:
                n += 1
                _ = rp.bbox, rp.centroid, rp.image
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0, help="belt seconds for the end-to-end measurement")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-plain", type=int, default=150, help="fragments for the plain composition")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved sorter/plain rounds for the ratio")
    ap.add_argument("--loop-seconds", type=float, default=10.0,
                    help="belt seconds of the CLI loop measurement (simulate_sort; 0: skip it)")
    ap.add_argument("--loop-seed", type=int, default=8)
    args = ap.parse_args()

    from foodvision.io.audit import AuditLog
    from foodvision.sim.walnut_line import LineConfig, SimulatedLine
    from foodvision.sorter.pipeline import WalnutSorter
    from foodvision.sorter.stream import StreamSegmenter
    from foodvision.sorter.training import default_model
    from foodvision.texture import extract_batch

    model, mpath = default_model(seed=0, log=lambda m: print(m, file=sys.stderr))
    print(f"model: {mpath.name}  features: {', '.join(model.feature_names)}")
    cfg = LineConfig()
    line = SimulatedLine(cfg, seed=args.seed)
    t0 = time.perf_counter()
    blocks = list(line.blocks(args.seconds))
    render = time.perf_counter() - t0
    belt_s = line.imaged_ticks / cfg.line_rate_hz
    n_truth = len(line.take_truth())
    print(f"line: {belt_s:.2f} s of belt, {len(blocks)} blocks of {cfg.block_lines} x {cfg.width_px}, "
          f"{n_truth} fragments; rendering took {render:.2f} s (not counted)")

    # warm-up (numba caches, first-call costs) on a separate sorter
    warm = WalnutSorter(model, cfg.nozzle_bank(), nominal_ticks_per_s=cfg.line_rate_hz)
    warm.warmup()                 # also freezes the garbage collector's view of the start-up objects
    for b in blocks[:8]:
        warm.process(b)

    # 1. the sorter end to end, with its audit log
    with tempfile.TemporaryDirectory() as td:
        with AuditLog(Path(td) / "audit.jsonl", fsync=False) as log:
            s = WalnutSorter(model, cfg.nozzle_bank(), nominal_ticks_per_s=cfg.line_rate_hz, audit=log)
            t0, c0 = time.perf_counter(), time.process_time()
            for b in blocks:
                s.process(b)
            s.finish()
            t_sorter, c_sorter = time.perf_counter() - t0, time.process_time() - c0
    n_obj = s.stats["objects"]
    rate_sorter = n_obj / t_sorter
    rtf = belt_s / t_sorter
    # the same with the features on two threads (both cores)
    from foodvision.sorter.pipeline import SorterConfig

    s2 = WalnutSorter(model, cfg.nozzle_bank(), nominal_ticks_per_s=cfg.line_rate_hz, config=SorterConfig(n_jobs=2))
    s2.warmup()
    t0 = time.perf_counter()
    for b in blocks:
        s2.process(b)
    s2.finish()
    t_sorter2 = time.perf_counter() - t0

    # stage timings: segmentation alone, features alone
    seg = StreamSegmenter(cfg.width_px, reference_level=225.0, threshold=0.9)
    t0 = time.perf_counter()
    segs = []
    for b in blocks:
        segs += seg.push(b)[0]
    t_seg = time.perf_counter() - t0
    crops = [(x.image, x.mask) for x in segs if x.area >= 300]
    t0 = time.perf_counter()
    extract_batch([c[0] for c in crops], [c[1] for c in crops], features=list(model.feature_names), errors="nan")
    t_feat = time.perf_counter() - t0
    # per-fragment cost of the model's features, one call per fragment (foodvision.texture.extract),
    # and of each family alone: what choosing a family costs on the line
    from foodvision.texture import FEATURE_FAMILIES, extract

    probe = crops[:200]
    fam_ms = {}
    for name, feats in [("model's 6", list(model.feature_names))] + list(FEATURE_FAMILIES.items()):
        extract(*probe[0], features=feats)
        t0 = time.perf_counter()
        for img, m in probe:
            extract(img, m, features=feats)
        fam_ms[name] = 1e3 * (time.perf_counter() - t0) / len(probe)
    t0 = time.perf_counter()
    n_plain_seg = _plain_segmentation(blocks)
    t_plain_seg = time.perf_counter() - t0

    # 2. the plain composition, on the same crops
    sub = crops[: args.n_plain]
    _plain_features(*sub[0])
    t0 = time.perf_counter()
    for img, m in sub:
        _plain_features(img, m)
    t_plain = time.perf_counter() - t0
    rate_plain = len(sub) / t_plain
    t0 = time.perf_counter()
    extract_batch([c[0] for c in sub], [c[1] for c in sub], errors="nan")
    t_all56 = time.perf_counter() - t0

    # interleaved rounds: the machine's load drifts, so compare measurements taken close together
    ratios = []
    for _ in range(args.rounds):
        with tempfile.TemporaryDirectory() as td:
            with AuditLog(Path(td) / "audit.jsonl", fsync=False) as log:
                sr = WalnutSorter(model, cfg.nozzle_bank(), nominal_ticks_per_s=cfg.line_rate_hz, audit=log)
                t0 = time.perf_counter()
                for b in blocks:
                    sr.process(b)
                sr.finish()
                r_s = sr.stats["objects"] / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        for img, m in sub[: max(20, len(sub) // 3)]:
            _plain_features(img, m)
        r_p = max(20, len(sub) // 3) / (time.perf_counter() - t0)
        ratios.append(r_s / r_p)
    ratio = rate_sorter / rate_plain
    print()
    print(f"{'stage':52s} {'time':>9s} {'rate':>14s}")
    print(f"{'sorter end to end (all stages, audit log)':52s} {t_sorter:8.3f}s {rate_sorter:10.0f} fr/s")
    for k, v in s.stage_seconds.items():
        print(f"{'    in the sorter: ' + k:52s} {v:8.3f}s")
    print(f"{'    in the sorter: scheduling, bookkeeping':52s} {t_sorter - sum(s.stage_seconds.values()):8.3f}s")
    print(f"{'sorter end to end, features on 2 threads (no audit)':52s} {t_sorter2:8.3f}s "
          f"{s2.stats['objects'] / t_sorter2:10.0f} fr/s")
    print(f"{'  segmentation + stitching (StreamSegmenter)':52s} {t_seg:8.3f}s {len(segs) / t_seg:10.0f} fr/s")
    print(f"{'  plain skimage label + regionprops, same blocks':52s} {t_plain_seg:8.3f}s "
          f"{n_plain_seg / t_plain_seg:10.0f} fr/s")
    print(f"{'  selected features only (extract_batch, 6)':52s} {t_feat:8.3f}s {len(crops) / t_feat:10.0f} fr/s")
    print(f"{'  all 56 features (foodvision.texture)':52s} {t_all56:8.3f}s {len(sub) / t_all56:10.0f} fr/s")
    print(f"{'plain skimage/pywt/scipy composition, 56 features':52s} {t_plain:8.3f}s {rate_plain:10.0f} fr/s")
    print()
    print("per fragment, foodvision.texture.extract(img, mask, features=...) one call each, "
          f"{len(probe)} fragments >= 12 mm^2:")
    for name, ms in fam_ms.items():
        print(f"    {name:30s} {ms:7.3f} ms")
    print()
    print(f"objects decided: {n_obj} in {belt_s:.2f} s of belt ({n_obj / belt_s:.0f}/s arriving)")
    print(f"throughput ratio sorter / plain composition: {ratio:.1f}x   (goal >= 25)")
    print(f"  interleaved rounds: {', '.join(f'{r:.1f}x' for r in ratios)}   median {np.median(ratios):.1f}x")
    print(f"realtime factor: {rtf:.2f}   (goal >= 2)   sorter CPU time {c_sorter:.2f} s for {t_sorter:.2f} s wall "
          f"(CPU realtime factor {belt_s / max(c_sorter, 1e-9):.2f})")
    print(f"latency p99: {s.latency.quantile(0.99):.1f} ms   late: {s.stats['late']}   "
          f"unejectable: {s.stats['unejectable']}")
    if args.loop_seconds > 0:
        _cli_loop(model, args, sub)
    print(f"cores: {os.cpu_count()}  load average: {os.getloadavg()[0]:.1f}")
    return 0


def _cli_loop(model, args, sub) -> None:
    """The loop ``walnut sort --simulate`` runs, both rendering modes, each against the plain composition
    timed right after it."""
    from foodvision.io.audit import AuditLog
    from foodvision.sorter.simulate import simulate_sort

    print()
    print(f"CLI loop (simulate_sort, audit log, accounting), {args.loop_seconds:g} s of belt, seed {args.loop_seed}:")
    n_p = max(20, len(sub) // 3)
    for mode in ("prerender", "process"):
        with tempfile.TemporaryDirectory() as td:
            with AuditLog(Path(td) / "audit.jsonl", fsync="background") as log:
                s = simulate_sort(args.loop_seconds, args.loop_seed, model, audit=log, render=mode)
        t0 = time.perf_counter()
        for img, m in sub[:n_p]:
            _plain_features(img, m)
        r_p = n_p / (time.perf_counter() - t0)
        r = s["loop_fragments_per_s"]
        print(f"    render={mode:9s} {s['fragments']} fragments in {s['wall_seconds']:.3f} s: {r:7.0f} fr/s, "
              f"{s['fragments'] / max(s['loop_cpu_seconds'], 1e-9):.0f} per CPU second of the loop "
              f"(sorter alone {s['fragments_per_s']:.0f}/s; waited {s['render_wait_seconds']:.3f} s for blocks, "
              f"rendering took {s['render_seconds']:.2f} s)   plain {r_p:.0f} fr/s   ratio {r / r_p:.1f}x "
              "(goal >= 2500 fr/s, ~33x)")


if __name__ == "__main__":
    sys.exit(main())
