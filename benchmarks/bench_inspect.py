"""Benchmark of the streaming inspector: real-time factor at 0.42 m/s and 1 m/s, 0.4 mm pitch.

Simulates a fillet pass with the twin (in memory), then times, in the same run:

* the project's inspector (:class:`foodvision.xray.pipeline.Inspector`: block
  kernels for LUT mapping and fusion, per-product compensation and detection,
  every product's crop written as ``rig inspect`` does), with the X-ray-only
  baseline on and off, in one thread and with 2 worker threads (the decisions
  of the four runs are compared; goal: realtime factor >= 2 at 1 m/s),
* the plain implementation a user would otherwise write for the per-tick part:
  a Python loop over CCD columns through the LUTs and over detector pixels
  for the fusion, then ``A - f_XL(D)`` per line (no detection: that would only
  add to its time),

and prints both times per tick, the ratio, and the real-time factor
``(n_ticks * pitch / belt_speed) / wall``.  Run: ``python benchmarks/bench_inspect.py [n_fillets]``.

``python benchmarks/bench_inspect.py --eval N [--seed S]`` (S = 100, 200, 300 tuning; 0, 1 held-out) instead measures
detection statistics (recall by category and size, false-positive fillets, with 95 % Wilson intervals) on a long
bone-heavy pass.

Detector development on the tuning passes without re-simulating (docs/inspection.md, "The limit of detection"):

* ``--capture N --seed S --out DIR``: simulate the evaluation pass once and store every product's lines;
* ``--compare DIR [DIR ...] [--only 0,3]``: replay the captured products through each configuration of
  :data:`COMPARE_CONFIGS` (the real ``Inspector`` per-product code) and print its ROC point, pooled
  over the passes;
* ``--oracle DIR``: the upper bound on bone recall from the ideal matched filter with each bone's true,
  noise-free projected signal (uses simulator truth: analysis only).
"""

from __future__ import annotations

import sys
import tempfile
import time

import numpy as np
from threadpoolctl import threadpool_limits


def plain_range_line(rows_by_cam, luts, n_pixels, max_gap=4.0):
    """Per-pixel Python version of RangeMapper.range_lines for one tick."""
    acc = np.zeros(n_pixels)
    cnt = np.zeros(n_pixels)
    for name, rows in rows_by_cam.items():
        pos, path = luts[name]
        H = pos.shape[0]
        us, ds = [], []
        for c, r in enumerate(rows):
            if not (r == r) or r < 0 or r > H - 1:
                us.append(np.nan)
                ds.append(np.nan)
                continue
            r0 = min(int(r), H - 2)
            w = r - r0
            us.append((1 - w) * pos[r0, c] + w * pos[r0 + 1, c])
            ds.append((1 - w) * path[r0, c] + w * path[r0 + 1, c])
        for c in range(len(us) - 1):
            u0, u1, d0, d1 = us[c], us[c + 1], ds[c], ds[c + 1]
            if not (u0 == u0 and u1 == u1 and d0 == d0 and d1 == d1) or abs(u1 - u0) > max_gap:
                continue
            for j in range(max(0, int(np.ceil(min(u0, u1)))), min(n_pixels - 1, int(np.floor(max(u0, u1)))) + 1):
                w = (j - u0) / (u1 - u0) if u1 != u0 else 0.0
                acc[j] += d0 + w * (d1 - d0)
                cnt[j] += 1
    with np.errstate(invalid="ignore"):
        return np.where(cnt > 0, acc / np.maximum(cnt, 1), np.nan)


def main(n_fillets: int = 12) -> None:
    from foodvision.sim.poultry import iter_fillet_pass, make_layout
    from foodvision.sim.rig import default_rig
    from foodvision.xray.compensation import attenuation
    from foodvision.xray.pipeline import Inspector, InspectorConfig
    from foodvision.xray.range import RangeMapper, load_rig_luts
    from foodvision.xray.source import IterSource

    rig = default_rig()
    luts, info = load_rig_luts(rig.truth())
    mapper = RangeMapper(luts, info["n_pixels"])
    lay = make_layout(np.random.default_rng(0), n_fillets, belt_x_range=tuple(rig.belt_x_range))
    t0 = time.perf_counter()
    blocks = list(iter_fillet_pass(lay, rig, seed=1, block=256))
    t_sim = time.perf_counter() - t0
    n = lay.n_ticks
    # warm-up (numba cache / JIT) on a short stream
    warm = IterSource(iter(blocks[:3]), n)
    list(Inspector(mapper, *warm.xray_references(), pitch_mm=rig.pitch_mm).run(warm))

    # as `rig inspect` runs it: every product's crop written, baseline on or off, 0 or 2 worker threads
    runs = {}
    for workers in (0, 2):
        for baseline in (True, False):
            with tempfile.TemporaryDirectory() as tmp:
                src = IterSource(iter(blocks), n)
                insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900,
                                 config=InspectorConfig(save_crops="all", baseline=baseline), crops_dir=tmp,
                                 workers=workers)
                c0, t0 = time.process_time(), time.perf_counter()
                res = [r.to_dict() for r in insp.run(src)]
                runs[workers, baseline] = (time.perf_counter() - t0, time.process_time() - c0,
                                           dict(insp.cpu_seconds), res)
    t_proj = runs[0, True][0]
    same = all(r[3] == runs[0, r_b][3] for (w, r_b), r in runs.items())
    decisions = all([p["decision"] for p in r[3]] == [p["decision"] for p in runs[0, True][3]]
                    for r in runs.values())
    # plain per-pixel version of the per-tick work on a sample of ticks
    dark, bright = blocks[0]["dark"], blocks[0]["bright"]
    sample = [b for b in blocks[1:] if b["k1"] > b["k0"]][len(blocks) // 3]
    m = insp.mapping
    k = min(40, sample["k1"] - sample["k0"])
    t0 = time.perf_counter()
    for i in range(k):
        rows = {c: p[0][i] for c, p in sample["profiles"].items()}
        D = plain_range_line(rows, mapper.luts, mapper.n_pixels)
        A = attenuation(sample["xray"][i:i + 1], dark, bright)[0]
        _ = A - m.attenuation(np.nan_to_num(D))
    t_plain_tick = (time.perf_counter() - t0) / k

    belt = 0.42
    line_s = n * rig.pitch_mm / 1000.0 / belt
    print(f"fillets {n_fillets}, ticks {n} ({line_s:.1f} s of line at {belt} m/s, {belt / rig.pitch_mm * 1000:.0f} "
          f"ticks/s); simulated in {t_sim:.1f} s; products {len(res)}")
    print(f"project inspector (whole pipeline incl. detection + baseline, crops written, one thread): {t_proj:.2f} s "
          f"= {1e3 * t_proj / n:.3f} ms/tick -> realtime_factor {line_s / t_proj:.2f}")
    line_1 = n * rig.pitch_mm / 1000.0 / 1.0
    print(f"at 1 m/s ({line_1:.2f} s of line): realtime_factor = line time / wall; 'CPU-bound' = line time / "
          f"max(calling-thread CPU, total CPU / 2), the factor on an idle 2-core machine")
    for (workers, baseline), (wall, cpu, th, _) in runs.items():
        bound = max(th["calling_thread"] if workers else cpu, cpu / 2 if workers else cpu)
        print(f"  workers {workers}, baseline {'on ' if baseline else 'off'}: wall {wall:6.2f} s  realtime_factor "
              f"{line_1 / wall:5.2f}   CPU {cpu:6.2f} s (calling thread {th['calling_thread']:.2f}, workers "
              f"{th['workers']:.2f}, reader {th['reader']:.2f}) -> CPU-bound factor {line_1 / bound:5.2f}")
    print(f"  identical products in all four runs (baseline fields aside): {decisions}; "
          f"workers 2 == workers 0 (all fields): {same}")
    print(f"plain per-pixel range+compensation only: {1e3 * t_plain_tick:.2f} ms/tick -> realtime_factor "
          f"{(rig.pitch_mm / 1000.0 / belt) / t_plain_tick:.2f}")
    print(f"ratio plain / project per tick: {t_plain_tick / (t_proj / n):.1f}x")


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return c - h, c + h


def evaluate_many(n_fillets: int, seed: int = 100, alphas=(1e-3, 1e-2, 3e-2)) -> None:
    """Recall and false-positive rate on a long bone-heavy pass.

    Targets: bone >= 2 mm recall >= 0.99 with <= 3 % of clean fillets rejected.

    Not a timing: the detection performance on ``n_fillets`` fillets (60 % contaminated, bone 70 %
    of the contaminants), true calibration, 95 % Wilson intervals; one simulated stream feeds one
    inspector per nominal false-alarm rate (the operating points of the detector).  The layout is
    drawn from ``seed`` and the noise from ``seed + 1``: seeds 100, 200 and 300 are the tuning passes the
    detector's settings were chosen on, seeds 0 and 1 the held-out passes its figures are reported on
    (docs/inspection.md).
    """
    from foodvision.sim.poultry import iter_fillet_pass
    from foodvision.xray.evaluate import evaluate
    from foodvision.xray.pipeline import Inspector, InspectorConfig
    from foodvision.xray.source import IterSource

    rig, mapper, lay = _eval_layout(n_fillets, seed)
    src = IterSource(iter_fillet_pass(lay, rig, seed=seed + 1, block=256), lay.n_ticks)
    insps = {a: Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900,
                          config=InspectorConfig(false_alarm_rate=a)) for a in alphas}
    res = {a: [] for a in alphas}
    for block in src.blocks():
        for a, insp in insps.items():
            res[a] += [r.to_dict() for r in insp.feed(block)]
    for a, insp in insps.items():
        res[a] += [r.to_dict() for r in insp.finish()]
    truth = lay.truth(rig.xray)
    print(f"{n_fillets} fillets, {lay.n_ticks} ticks")
    for a in alphas:
        for name, key, dk in (("compensated", "detections", "decision"),
                              ("baseline", "baseline_detections", "baseline_decision")):
            ev = evaluate(truth, res[a], key=key, decision_key=dk)
            nfp = len(ev["false_positive_indices"])
            lo, hi = wilson(nfp, ev["clean_fillets"])
            print(f"alpha {a:g} {name}: false-positive fillets {nfp}/{ev['clean_fillets']} = "
                  f"{ev['false_positive_fillets']:.3f} (95 % CI {lo:.3f}-{hi:.3f})")
            for cat, d in ev["detection"].items():
                bins = ", ".join(f"{b['min']:g}-{b['max']:g} mm {b['detected']}/{b['n']}" for b in d["by_size_mm"])
                ge2 = [(b["detected"], b["n"]) for b in d["by_size_mm"] if b["min"] >= 2.0]
                k2, n2 = sum(x for x, _ in ge2), sum(y for _, y in ge2)
                lo2, hi2 = wilson(k2, n2)
                print(f"  {cat:8s} {bins}; >= 2 mm {k2}/{n2} (95 % CI {lo2:.3f}-{hi2:.3f})")
                if len(d.get("by_kind", {})) > 1:
                    for kind, kd in d["by_kind"].items():
                        lo3, hi3 = wilson(kd["detected_ge_2mm"], kd["n_ge_2mm"])
                        print(f"    {kind:15s} all sizes {kd['detected']}/{kd['n']}; >= 2 mm "
                              f"{kd['detected_ge_2mm']}/{kd['n_ge_2mm']} (95 % CI {lo3:.3f}-{hi3:.3f})")


def _eval_layout(n_fillets: int, seed: int):
    """The bone-heavy evaluation pass of :func:`evaluate_many` (layout from ``seed``; noise from ``seed + 1``)."""
    from foodvision.sim.poultry import make_layout
    from foodvision.sim.rig import default_rig
    from foodvision.xray.range import RangeMapper, load_rig_luts

    rig = default_rig()
    luts, info = load_rig_luts(rig.truth())
    mapper = RangeMapper(luts, info["n_pixels"])
    w = {"bone": 0.7, "metal": 0.075, "glass": 0.075, "stone": 0.075, "plastic": 0.075}
    lay = make_layout(np.random.default_rng(seed), n_fillets, belt_x_range=tuple(rig.belt_x_range),
                      contaminated_fraction=0.6, category_weights=w)
    return rig, mapper, lay


def capture(n_fillets: int, seed: int, out: str) -> None:
    """Simulate the evaluation pass once and store every product's lines (A, D, flags) for :func:`compare`.

    Each product the default inspector cuts out of the stream is written as ``product_NNNNN.npz``
    (its buffered lines, float32, full detector width); ``meta.json`` holds the truth, the
    references and the default inspector's results.  Replaying the products in order through
    ``Inspector._finish_product`` of any configuration reproduces that configuration's
    per-product inspection exactly (the f_XL accumulator and the blur estimate see the same
    data in the same order); only the product segmentation is the default one.
    """
    import json
    from pathlib import Path

    from foodvision.io.atomic import atomic_write_npz, atomic_write_text
    from foodvision.sim.poultry import iter_fillet_pass
    from foodvision.xray.pipeline import Inspector
    from foodvision.xray.source import IterSource

    rig, mapper, lay = _eval_layout(n_fillets, seed)
    outp = Path(out)
    outp.mkdir(parents=True, exist_ok=False)
    src = IterSource(iter_fillet_pass(lay, rig, seed=seed + 1, block=256), lay.n_ticks)
    dark, bright = src.xray_references()

    class _Capturing(Inspector):
        def _finish_product(self):
            rows = list(self._pre) + self._buf
            res = super()._finish_product()
            atomic_write_npz(outp / f"product_{res.index:05d}.npz",
                             {"ticks": np.array([r[0] for r in rows]),
                              "A": np.stack([r[1] for r in rows]).astype(np.float32),
                              "D": np.stack([r[2] for r in rows]).astype(np.float32),
                              "F": np.stack([r[3] for r in rows]), "bad": np.array([r[4] for r in rows])})
            return res

    insp = _Capturing(mapper, dark, bright, pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900)
    t0 = time.perf_counter()
    res = [r.to_dict() for r in insp.run(src)]
    meta = {"n_fillets": n_fillets, "seed": seed, "n_ticks": lay.n_ticks, "pitch_mm": rig.pitch_mm,
            "truth": lay.truth(rig.xray), "dark": np.asarray(dark).tolist(), "bright": np.asarray(bright).tolist(),
            "default_results": res, "n_pixels": int(mapper.n_pixels)}
    atomic_write_text(outp / "meta.json", json.dumps(meta))
    print(f"captured {len(res)} products of {n_fillets} fillets (seed {seed}) in {time.perf_counter() - t0:.0f} s "
          f"to {out}")


def replay(capture_dir: str, config, pixel_mm: float = 700 / 1900) -> list[dict]:
    """Inspect the captured products of :func:`capture` with ``config``; the ``ProductResult`` dicts."""
    return list(replay_iter(capture_dir, config, pixel_mm))


def replay_iter(capture_dir: str, config, pixel_mm: float = 700 / 1900):
    """:func:`replay`, one product at a time."""
    import json
    from pathlib import Path

    from foodvision.sim.rig import default_rig
    from foodvision.xray.pipeline import Inspector
    from foodvision.xray.range import RangeMapper, load_rig_luts

    cap = Path(capture_dir)
    meta = json.loads((cap / "meta.json").read_text())
    rig = default_rig()
    luts, info = load_rig_luts(rig.truth())
    mapper = RangeMapper(luts, info["n_pixels"])
    insp = Inspector(mapper, np.array(meta["dark"]), np.array(meta["bright"]), pitch_mm=meta["pitch_mm"],
                     pixel_mm=pixel_mm, config=config)
    for f in sorted(cap.glob("product_*.npz")):
        z = np.load(f)
        A, D = z["A"].astype(np.float64), z["D"].astype(np.float64)
        insp._pre.clear()
        insp._buf = [(int(t), A[i], D[i], z["F"][i], bool(z["bad"][i])) for i, t in enumerate(z["ticks"])]
        yield insp._finish_product().to_dict()


def roc_line(truth: dict, res: list[dict], label: str, key: str = "detections", dk: str = "decision") -> str:
    """One ROC point: false-positive fillets and bone >= 2 mm recall (k/n, 95 % Wilson CI)."""
    from foodvision.xray.evaluate import evaluate

    ev = evaluate(truth, res, key=key, decision_key=dk)
    nfp = len(ev["false_positive_indices"])
    ge2 = [(b["detected"], b["n"]) for b in ev["detection"]["bone"]["by_size_mm"] if b["min"] >= 2.0]
    k2, n2 = sum(x for x, _ in ge2), sum(y for _, y in ge2)
    lo, hi = wilson(k2, n2)
    b12 = ev["detection"]["bone"]["by_size_mm"][0]
    return (f"{label:42s} FP {nfp:2d}/{ev['clean_fillets']}  bone>=2mm {k2}/{n2} = {k2 / max(n2, 1):.3f} "
            f"(CI {lo:.3f}-{hi:.3f})  bone 1-2 {b12['detected']}/{b12['n']}")


def oracle_bound(capture_dir: str, max_size_mm: float = 3.5) -> None:
    """Upper bound on bone recall: the matched filter with each bone's TRUE projected signal (analysis only).

    For every bone of 2 to ``max_size_mm`` mm in the captured pass the simulator renders the noise-free
    extra attenuation ``s`` the bone adds to its fillet (blurred like the detector), and with the
    detector's own noise model ``sigma`` and search mask the expected z of the ideal matched filter is
    ``SNR = sqrt(sum s^2 / sigma^2)``: no linear detector, not even one that knows the bone's shape, does
    better on average.  A detector that searches the product still needs at least the threshold ``t``
    of one field over the product (the EC threshold of the default detector at alpha 1e-2 and 3e-2), so
    the expected number of misses of any such detector is at least ``sum Phi(t - SNR)``.  Bones above
    ``max_size_mm`` are counted as detected (SNR > 10 there).  Prints the per-bone table and the bound.
    Uses simulator truth: a benchmark analysis, never part of the pipeline.
    """
    import copy
    import json
    import math
    from pathlib import Path

    from scipy import ndimage as ndi
    from scipy.ndimage import gaussian_filter1d
    from scipy.stats import norm

    import foodvision.xray.product as pipeline  # where the inspector calls the detector
    from foodvision.sim.poultry import render_xray_lines
    from foodvision.xray.detection import _kernels, estimate_smoothness, euler_threshold, whitened_filter
    from foodvision.xray.pipeline import InspectorConfig

    meta = json.loads((Path(capture_dir) / "meta.json").read_text())
    rig, _, lay = _eval_layout(meta["n_fillets"], meta["seed"])
    seen = []
    orig = pipeline.detect_contaminants

    def spy(residual, sigma, valid, *args, **kw):
        out = orig(residual, sigma, valid, *args, **kw)
        seen.append((residual, sigma, valid))
        return out

    pipeline.detect_contaminants = spy
    try:
        rows = []
        cfg = InspectorConfig()
        results = replay_iter(capture_dir, cfg)
        k_iso = _kernels(cfg.smooth_sigma_px, 0, 1.0, 1.0)[0][0]
        n_ge2 = 0
        for res in results:
            comp = seen[0] if len(seen) == 2 else None  # compensated call first, baseline second
            seen.clear()
            t0, u0 = res["ticks"][0], res["u_range"][0]
            fs = [f for f in meta["truth"]["fillets"]
                  if min(f["ticks"][1], res["ticks"][1]) - max(f["ticks"][0], res["ticks"][0]) > 0]
            bones = [(f, i, c) for f in fs for i, c in enumerate(f["contaminants"])
                     if c["category"] == "bone" and c["size_mm"] >= 2.0]
            n_ge2 += len(bones)
            bones = [b for b in bones if b[2]["size_mm"] < max_size_mm]
            if not bones or comp is None:
                continue
            r, sig, v = comp
            zf = whitened_filter(r, sig, v, k_iso)
            vals = zf[v]
            med = float(np.median(vals))
            z = np.where(v, (zf - med) / (1.4826 * float(np.median(np.abs(vals - med)))), 0.0)
            lt, lu = estimate_smoothness(z, v)
            nb = int((v & ~ndi.binary_erosion(v, border_value=0)).sum())
            ts = [euler_threshold(a, int(v.sum()), nb, [(lt, lu)]) for a in (1e-2, 3e-2)]
            for f, ci, c in bones:
                one = copy.deepcopy(lay)
                one.fillets = [one.fillets[f["index"]]]
                without = copy.deepcopy(one)
                without.fillets[0].contaminants = [x for j, x in enumerate(without.fillets[0].contaminants) if j != ci]
                tt = [gaussian_filter1d(render_xray_lines(L, rig.xray, t0, t0 + r.shape[0], np.random.default_rng(0))
                                        ["transmission"], rig.xray.blur_sigma_px, axis=1, mode="nearest")
                      for L in (one, without)]
                sfull = (np.log(tt[1]) - np.log(tt[0]))[:, u0:u0 + r.shape[1]]
                w = np.where(v, 1.0 / sig ** 2, 0.0)
                snr = math.sqrt(float(np.sum(sfull * sfull * w)))
                ti, ui = int(round(c["tick"] - t0)), int(round(c["u"] - u0))
                zl = z[max(ti - 3, 0):ti + 4, max(ui - 3, 0):ui + 4]
                rows.append((c["size_mm"], c["kind"], c["fraction"], snr, float(zl.max()) if zl.size else -9.0, *ts))
    finally:
        pipeline.detect_contaminants = orig
    rows.sort(key=lambda x: x[3])
    print(f"seed {meta['seed']}: {n_ge2} bones >= 2 mm, {len(rows)} of 2-{max_size_mm:g} mm analysed")
    print("size_mm kind            calcified  SNR_ideal  z_default_at_bone  t(1e-2)")
    for x in rows:
        flag = "  MISSED" if x[4] <= x[5] else ""
        print(f"{x[0]:7.2f} {x[1]:15s} {x[2]:9.2f} {x[3]:10.2f} {x[4]:18.2f} {x[5]:8.2f}{flag}")
    R = np.array([x[3:] for x in rows]).reshape(-1, 4)
    for j, a in ((2, "1e-2"), (3, "3e-2")):
        m = float(np.sum(norm.sf(R[:, 0] - R[:, j])))
        print(f"alpha {a}: expected misses of the ideal-template scan >= {m:.2f} -> recall of bone >= 2 mm "
              f"<= {1 - m / max(n_ge2, 1):.3f}")
    print(f"default detector: {int(np.sum(R[:, 1] <= R[:, 2]))} of these below t(1e-2) at the bone")


#: Detector configurations compared by ``--compare`` (name -> InspectorConfig keyword arguments).
COMPARE_CONFIGS = {
    "isotropic sigma 1 (default), alpha 1e-2": {},
    "isotropic sigma 1, alpha 2e-2": {"false_alarm_rate": 2e-2},
    "isotropic sigma 1, alpha 3e-2": {"false_alarm_rate": 3e-2},
    "iso + 6 orient. 1.4x0.9, rotation EC, 1e-2": {"n_orientations": 6},
    "iso + 6 orient. 1.4x0.9, rotation EC, 3e-2": {"n_orientations": 6, "false_alarm_rate": 3e-2},
}

COMPARE_CONFIGS_KEYS = list(COMPARE_CONFIGS)


def compare(capture_dirs, names=None) -> None:
    """ROC points (FP fillets, bone >= 2 mm) of :data:`COMPARE_CONFIGS` replayed on captured tuning passes."""
    import json
    from pathlib import Path

    from foodvision.xray.pipeline import InspectorConfig

    names = names or list(COMPARE_CONFIGS)
    for name in names:
        truths, results = [], []
        for d in capture_dirs:
            truths.append(json.loads((Path(d) / "meta.json").read_text())["truth"])
            results.append(replay(d, InspectorConfig(**COMPARE_CONFIGS[name])))
        # pool the passes: one truth with the fillets of all (indices made unique, ticks offset)
        pooled, res = {"fillets": []}, []
        off, base = 0, 0
        for tr, rs in zip(truths, results):
            for f in tr["fillets"]:
                g = dict(f, index=f["index"] + base, ticks=[f["ticks"][0] + off, f["ticks"][1] + off])
                g["contaminants"] = [dict(c, tick=c["tick"] + off) for c in f["contaminants"]]
                pooled["fillets"].append(g)
            for r in rs:
                res.append(dict(r, ticks=[r["ticks"][0] + off, r["ticks"][1] + off],
                                detections=[dict(d, bbox=[d["bbox"][0] + off, d["bbox"][1] + off, *d["bbox"][2:]])
                                            for d in r["detections"]]))
            off += tr["n_ticks"] + 10
            base += len(tr["fillets"])
        print(roc_line(pooled, res, name), flush=True)


if __name__ == "__main__":
    with threadpool_limits(1):
        if len(sys.argv) > 2 and sys.argv[1] == "--compare":
            args = sys.argv[2:]
            only = None
            if "--only" in args:
                i = args.index("--only")
                only = [COMPARE_CONFIGS_KEYS[int(j)] for j in args[i + 1].split(",")]
                args = args[:i] + args[i + 2:]
            compare(args, only)
        elif len(sys.argv) > 2 and sys.argv[1] == "--oracle":
            oracle_bound(sys.argv[2])
        elif len(sys.argv) > 2 and sys.argv[1] == "--capture":
            seed = int(sys.argv[sys.argv.index("--seed") + 1]) if "--seed" in sys.argv else 100
            capture(int(sys.argv[2]), seed, sys.argv[sys.argv.index("--out") + 1])
        elif len(sys.argv) > 2 and sys.argv[1] == "--eval":
            seed = int(sys.argv[sys.argv.index("--seed") + 1]) if "--seed" in sys.argv else 100
            evaluate_many(int(sys.argv[2]), seed=seed)
        else:
            main(int(sys.argv[1]) if len(sys.argv) > 1 else 12)
