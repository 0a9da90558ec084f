"""Benchmark of foodvision.texture against the plain composition a user would write.

    python benchmarks/bench_texture.py [--n 200] [--repeat 5] [--json]

Times, in the same run and on one thread each, the 56 features of section 5.3
on 100 x 100 fragments with an elliptical mask:

* ``peer``: a plain scikit-image / PyWavelets / SciPy / numpy composition of the
  *same* 56 features (written below, checked to agree with foodvision), and
* ``foodvision.texture.extract`` (numba kernels, OpenCV DFT with cached filter
  spectra);

and prints the ratio, the batch rate of ``extract_batch`` on all cores, and
the rate for a 6-feature subset.  Numba is warmed up before timing; OpenCV's own
threads are off (``cv2.setNumThreads(1)``), so "one thread" means one.  Timings are
the best of ``--repeat`` passes (the machine may be shared).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")          # one thread for the peer's BLAS/FFT too

import cv2
import numpy as np
import pywt
from scipy import ndimage as ndi
from scipy import signal

from foodvision.texture import FEATURE_NAMES, extract, extract_batch

cv2.setNumThreads(1)   # one thread inside OpenCV too: extract_batch's parallelism is its own thread pool

# --------------------------------------------------------------------------------------------
# The plain composition (what a user would write with the usual libraries)
# --------------------------------------------------------------------------------------------
_RING8 = [(-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1)]
_RIU2 = np.array([bin(c).count("1") if bin(c ^ (((c >> 1) | ((c & 1) << 7)) & 255)).count("1") <= 2 else 9
                  for c in range(256)])
_FSIG = math.sqrt(2 * math.log(2)) / (2 * math.pi) * 3


def _gabor_kernel(f: float) -> np.ndarray:
    sigma = _FSIG / f
    r = math.ceil(3 * sigma)
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    rho = np.hypot(x, y)
    return np.exp(-rho ** 2 / (2 * sigma ** 2)) / (2 * math.pi * sigma ** 2) * np.exp(2j * math.pi * f * rho)


_KERNELS = [_gabor_kernel(math.sqrt(2) / k) for k in (4, 8, 16, 32)]


def _shift(a: np.ndarray, dr: int, dc: int, fill) -> np.ndarray:
    """a[r + dr, c + dc] (fill outside)."""
    out = np.full_like(a, fill)
    h, w = a.shape
    out[max(0, -dr):h - max(0, dr), max(0, -dc):w - max(0, dc)] = a[max(0, dr):h - max(0, -dr) or None,
                                                                    max(0, dc):w - max(0, -dc) or None]
    return out


def plain_features(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    g = img.astype(np.int64)
    # LBP riu2 and VAR on the interior (3 x 3 erosion of the mask, image border excluded)
    inner = ndi.binary_erosion(mask, np.ones((3, 3), bool), border_value=0)
    nb = np.stack([_shift(g, dr, dc, 0) for dr, dc in _RING8])
    code = np.sum((nb >= g) << np.arange(8)[:, None, None], axis=0)
    lbp = np.bincount(_RIU2[code[inner]], minlength=10) / inner.sum()
    var = np.sort(nb[:, inner].astype(np.float64).var(axis=0))
    cent = var[(np.arange(1, 12) * var.size + 11) // 12 - 1]       # first value where the NCH >= k/12
    # circular Gabor: mean-subtracted foreground on a zero background, FFT convolution
    x = np.where(mask, img - img[mask].mean(), 0.0)
    gab = []
    for k in _KERNELS:
        mag = np.abs(signal.fftconvolve(x, k, mode="same"))[mask]
        gab += [mag.mean(), mag.std()]
    # wavelet: stationary Haar (= DWT energies averaged over grid placements), zero background
    rows, cols = np.nonzero(mask.any(1))[0], np.nonzero(mask.any(0))[0]
    sub = x[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    h, w = sub.shape
    sub = np.pad(sub, ((7, 7 + (-(h + 14)) % 8), (7, 7 + (-(w + 14)) % 8)))
    co = pywt.swt2(sub, "haar", level=3, norm=True, trim_approx=True)
    e = np.array([np.sum(co[0] ** 2)] + [sum(np.sum(d ** 2) for d in co[i]) for i in (3, 2, 1)])
    wav = e / e.sum()
    # CS-GLCM, chessboard rings r = 1, 2, ordered pairs of foreground pixels, 16 levels
    q = g // 16
    qm = q[mask].astype(np.float64)
    mu, sd = qm.mean(), qm.std()
    ii, jj = np.meshgrid(np.arange(16), np.arange(16), indexing="ij")
    glcm = []
    for r in (1, 2):
        c = np.zeros(256)
        for dr in range(-r, r + 1):
            for dc in range(-r, r + 1):
                if max(abs(dr), abs(dc)) != r:
                    continue
                both = mask & _shift(mask, dr, dc, False)
                c += np.bincount(q[both] * 16 + _shift(q, dr, dc, 0)[both], minlength=256)
        c = (c / c.sum()).reshape(16, 16)
        nz = c[c > 0]
        glcm += [-(nz * np.log2(nz)).sum(), (c ** 2).sum(), ((ii - jj) ** 2 * c).sum(),
                 (c / (1 + abs(ii - jj))).sum(), ((ii - mu) * (jj - mu) * c).sum() / sd ** 2]
    # histogram: 7 equal bins over [0, 256), bin centres as values
    nh = np.histogram(img[mask], bins=np.ceil(256 * np.arange(8) / 7) - 0.5)[0] / mask.sum()
    val = (np.arange(7) + 0.5) * 256 / 7 - 0.5
    mean = (val * nh).sum()
    vr = ((val - mean) ** 2 * nh).sum()
    nz = nh[nh > 0]
    hist = list(nh) + [mean, vr, -(nz * np.log2(nz)).sum(), (nh ** 2).sum(),
                       ((val - mean) ** 3 * nh).sum() / vr ** 1.5, ((val - mean) ** 4 * nh).sum() / vr ** 2 - 3]
    return np.concatenate([lbp, cent, gab, wav, glcm, hist])


# --------------------------------------------------------------------------------------------
def fragments(n: int, size: int = 100, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """n textured size x size fragments with a (randomly oriented) elliptical mask."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:size, :size] - (size - 1) / 2
    imgs, masks = [], []
    for _ in range(n):
        t = ndi.gaussian_filter(rng.normal(size=(size, size)), rng.uniform(0.5, 3))
        img = np.clip(128 + 40 * t / t.std(), 0, 255).astype(np.uint8)
        a, b, th = size / 2, size / 2 * rng.uniform(0.6, 1.0), rng.uniform(0, np.pi)
        u = xx * np.cos(th) + yy * np.sin(th)
        v = -xx * np.sin(th) + yy * np.cos(th)
        imgs.append(img)
        masks.append((u / a) ** 2 + (v / b) ** 2 <= 1)
    return imgs, masks


def best_time(fn, repeat: int, clock=time.perf_counter) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def invariance(shared: str) -> dict:
    """Measurements quoted in docs/texture.md: arbitrary angles, the plain DWT, skimage's LBP."""
    import csv
    from pathlib import Path

    import tifffile
    from skimage.feature import local_binary_pattern
    from skimage.transform import rotate

    from foodvision.texture import FEATURE_FAMILIES
    from foodvision.texture.lbp import riu2_labels

    base = Path(shared) / "brodatz_rotated"          # e.g. tests/data/brodatz_rotated
    if not base.is_dir():
        base = Path(shared) / "data" / "brodatz_rotated"
    with open(base / "labels.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    tiles = {(r["class"], int(r["angle_deg"]), r["path"]): np.asarray(tifffile.imread(base / r["path"])) for r in rows}
    out: dict = {}
    # (1) digital rotation of the 0-degree tiles by arbitrary angles, central disc of radius 44 px
    yy, xx = np.mgrid[:128, :128] - 63.5
    disc = xx ** 2 + yy ** 2 <= 44 ** 2
    zero = [img for (c, a, p), img in tiles.items() if a == 0][::4]
    fam_idx = {f: [FEATURE_NAMES.index(n) for n in names] for f, names in FEATURE_FAMILIES.items()}
    ref = np.array([extract(t, disc) for t in zero])
    scale = ref.std(axis=0) + 1e-12            # spread of each feature over the textures
    for angle in (10, 30, 45, 60, 80):
        rot = np.array([extract((rotate(t, angle, order=3, preserve_range=True) + 0.5).clip(0, 255).astype(np.uint8),
                                disc) for t in zero])
        shift = np.abs(rot - ref) / scale      # change in units of the between-texture spread
        out[f"digital_rotation_{angle}deg_median_shift_per_family"] = {
            f: round(float(np.median(shift[:, i])), 3) for f, i in fam_idx.items()}
        rel = np.abs(rot - ref) / np.maximum(np.abs(ref), 1e-12)
        out[f"digital_rotation_{angle}deg_median_rel_change_per_family"] = {
            f: round(float(np.median(rel[:, i])), 3) for f, i in fam_idx.items()}
    # (2) physical rotations of the USC-SIPI set: class-mean shift / within-class std at 30, 60 deg
    classes = sorted({c for c, _, _ in tiles})
    feats = {key: extract(img) for key, img in tiles.items()}
    for angle in (30, 60):
        shifts = []
        for c in classes:
            a0 = np.array([v for (cc, a, _), v in feats.items() if cc == c and a == 0])
            a1 = np.array([v for (cc, a, _), v in feats.items() if cc == c and a == angle])
            shifts.append(np.abs(a1.mean(0) - a0.mean(0)) / (a0.std(0) + 1e-12))
        med = np.median(shifts, axis=0)
        out[f"physical_{angle}deg_median_class_shift_per_family"] = {
            f: round(float(np.median(med[i])), 3) for f, i in fam_idx.items()}
    # (3) the plain (one-placement) Haar DWT under rot90/flips on 24-80 px elliptical fragments
    rng = np.random.default_rng(1)
    worst = np.zeros(4)
    for _ in range(40):
        h, w = rng.integers(24, 80, 2)
        t = ndi.gaussian_filter(rng.normal(size=(h, w)), rng.uniform(0, 3))
        img = np.clip(128 + 40 * t / t.std(), 0, 255).astype(np.uint8)
        y, x = np.mgrid[:h, :w]
        m = ((y - h / 2) / (h / 2)) ** 2 + ((x - w / 2) / (w / 2)) ** 2 <= 1

        def plain_dwt(im, mk):
            xx_ = np.where(mk, im - im[mk].mean(), 0.0)
            hh, ww = xx_.shape
            xx_ = np.pad(xx_, ((0, (-hh) % 8), (0, (-ww) % 8)))
            c = pywt.wavedec2(xx_, "haar", mode="periodization", level=3)
            e = np.array([np.sum(c[0] ** 2)] + [sum(np.sum(d ** 2) for d in c[k]) for k in (3, 2, 1)])
            return e / e.sum()

        p0 = plain_dwt(img, m)
        for f in (np.rot90, np.fliplr, np.flipud, np.transpose):
            worst = np.maximum(worst, np.abs(plain_dwt(f(img), f(m)) - p0) / p0)
    out["plain_dwt_max_rel_change_rot90_flips"] = dict(zip(["L3", "H1", "H2", "H3"], np.round(worst, 3).tolist()))
    # (4) skimage.feature.local_binary_pattern(P=8, R=1, 'uniform') vs our 3 x 3 riu2
    diff, l1 = [], []
    for img in zero:
        ours = riu2_labels(img)
        sk = local_binary_pattern(img, 8, 1, method="uniform").astype(int)
        inner = ours >= 0
        diff.append(np.mean(ours[inner] != sk[inner]))
        l1.append(np.abs(np.bincount(ours[inner], minlength=10) - np.bincount(sk[inner], minlength=10)).sum()
                  / inner.sum())
    out["skimage_lbp_pixels_labelled_differently"] = round(float(np.mean(diff)), 3)
    out["skimage_lbp_histogram_l1_distance"] = round(float(np.mean(l1)), 3)
    return out


SUBSET6 = ["lbp_9", "var_c06", "gabor_mean_f8", "glcm_contrast_r1", "hist_mean", "hist_bin_3"]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=200, help="fragments per timing pass")
    ap.add_argument("--repeat", type=int, default=5, help="passes; the best is reported")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    ap.add_argument("--invariance", metavar="DATA", default=None,
                    help="instead of timing, print the invariance measurements of docs/texture.md "
                         "(DATA: the folder holding brodatz_rotated/ or data/brodatz_rotated/, e.g. tests/data)")
    args = ap.parse_args(argv)
    if args.invariance:
        res = invariance(args.invariance)
        print(json.dumps(res, indent=1))
        return res

    imgs, masks = fragments(args.n)
    # warm-up (numba compilation or cache load, filter spectra) and agreement check
    ours = np.array([extract(i, m) for i, m in zip(imgs[:20], masks[:20])])
    peer = np.array([plain_features(i, m) for i, m in zip(imgs[:20], masks[:20])])
    rel = np.abs(ours - peer) / np.maximum(np.abs(peer), 1e-9)
    worst = int(np.argmax(rel.max(axis=0)))
    extract_batch(imgs[:8], masks[:8], n_jobs=-1)
    extract_batch(imgs[:8], masks[:8], features=SUBSET6)

    n = args.n
    # interleave the passes of the peer and of foodvision so that a change in the machine's
    # load hits both; keep the best pass of each
    # wall time, and the process's CPU time (steadier when other jobs share the cores)
    t_peer = t_ours = c_peer = c_ours = math.inf
    for _ in range(args.repeat):
        for clock, kind in ((time.perf_counter, "wall"), (time.process_time, "cpu")):
            tp = best_time(lambda: [plain_features(i, m) for i, m in zip(imgs, masks)], 1, clock) / n
            to = best_time(lambda: [extract(i, m) for i, m in zip(imgs, masks)], 1, clock) / n
            if kind == "wall":
                t_peer, t_ours = min(t_peer, tp), min(t_ours, to)
            else:
                c_peer, c_ours = min(c_peer, tp), min(c_ours, to)
    cores = os.cpu_count() or 1
    t_batch = best_time(lambda: extract_batch(imgs, masks, n_jobs=-1), args.repeat) / n
    t_sub = best_time(lambda: extract_batch(imgs, masks, features=SUBSET6), args.repeat) / n
    t_sub2 = best_time(lambda: extract_batch(imgs, masks, features=SUBSET6, n_jobs=-1), args.repeat) / n
    out = {
        "fragment": "100 x 100, elliptical mask", "n_fragments": n,
        "peer_ms_per_fragment": round(t_peer * 1e3, 3),
        "foodvision_ms_per_fragment": round(t_ours * 1e3, 3),
        "speedup": round(t_peer / t_ours, 1),
        "peer_cpu_ms_per_fragment": round(c_peer * 1e3, 3),
        "foodvision_cpu_ms_per_fragment": round(c_ours * 1e3, 3),
        "speedup_cpu": round(c_peer / c_ours, 1),
        "batch_fragments_per_s": round(1 / t_batch), "batch_cores": cores,
        "subset6": SUBSET6,
        "subset6_fragments_per_s_1_thread": round(1 / t_sub),
        "subset6_fragments_per_s_all_cores": round(1 / t_sub2),
        "max_rel_diff_vs_peer": float(rel.max()), "max_rel_diff_feature": FEATURE_NAMES[worst],
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"56 features, {out['fragment']}, {n} fragments, best of {args.repeat}")
        print(f"  plain skimage/PyWavelets/SciPy composition : {out['peer_ms_per_fragment']:8.3f} ms/fragment")
        print(f"  foodvision.texture.extract (1 thread)      : {out['foodvision_ms_per_fragment']:8.3f} ms/fragment")
        print(f"  speed-up                                   : {out['speedup']:8.1f} x")
        print(f"  same in process CPU time                   : {out['peer_cpu_ms_per_fragment']:8.3f} vs "
              f"{out['foodvision_cpu_ms_per_fragment']:.3f} ms/fragment, {out['speedup_cpu']:.1f} x")
        print(f"  extract_batch on {cores} cores                  : {out['batch_fragments_per_s']:8d} fragments/s")
        print(f"  6-feature subset, 1 thread                 : "
              f"{out['subset6_fragments_per_s_1_thread']:8d} fragments/s")
        print(f"  6-feature subset, {cores} cores                 : "
              f"{out['subset6_fragments_per_s_all_cores']:8d} fragments/s")
        print(f"  agreement with the peer: max relative difference {rel.max():.2e} ({FEATURE_NAMES[worst]})")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
