"""Benchmark of the streaming inspector (issue 4): real-time factor at 0.42 m/s, 0.4 mm pitch.

Simulates a fillet pass with the twin (in memory), then times, in the same run:

* the project's inspector (:class:`foodvision.xray.pipeline.Inspector`: block
  kernels for LUT mapping and fusion, per-product compensation and detection),
* the plain implementation a user would otherwise write for the per-tick part:
  a Python loop over CCD columns through the LUTs and over detector pixels
  for the fusion, then ``A - f_XL(D)`` per line (no detection: that would only
  add to its time),

and prints both times per tick, the ratio, and the real-time factor
``(n_ticks * pitch / belt_speed) / wall``.  Run: ``python benchmarks/bench_inspect.py [n_fillets]``.

``python benchmarks/bench_inspect.py --eval N [--seed S]`` (S = 100 tuning, 0 held-out) instead measures detection statistics (recall by
category and size, false-positive fillets, with 95 % Wilson intervals) on a long bone-heavy pass.
"""

from __future__ import annotations

import sys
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
    from foodvision.xray.pipeline import Inspector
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

    src = IterSource(iter(blocks), n)
    insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900)
    t0 = time.perf_counter()
    res = list(insp.run(src))
    t_proj = time.perf_counter() - t0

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
    print(f"project inspector (whole pipeline incl. detection + baseline): {t_proj:.2f} s = "
          f"{1e3 * t_proj / n:.3f} ms/tick -> realtime_factor {line_s / t_proj:.2f}")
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
    """Recall and false-positive rate on a long bone-heavy pass (statistics for the issue's targets).

    Not a timing: the detection performance on ``n_fillets`` fillets (60 % contaminated, bone 70 %
    of the contaminants), true calibration, 95 % Wilson intervals; one simulated stream feeds one
    inspector per nominal false-alarm rate (the operating points of the detector).  The layout is
    drawn from ``seed`` and the noise from ``seed + 1``: seed 100 is the tuning pass the detector's
    settings were chosen on, seed 0 the held-out pass its figures are reported on (docs/inspection.md).
    """
    from foodvision.sim.poultry import iter_fillet_pass, make_layout
    from foodvision.sim.rig import default_rig
    from foodvision.xray.evaluate import evaluate
    from foodvision.xray.pipeline import Inspector, InspectorConfig
    from foodvision.xray.range import RangeMapper, load_rig_luts
    from foodvision.xray.source import IterSource

    rig = default_rig()
    luts, info = load_rig_luts(rig.truth())
    mapper = RangeMapper(luts, info["n_pixels"])
    w = {"bone": 0.7, "metal": 0.075, "glass": 0.075, "stone": 0.075, "plastic": 0.075}
    lay = make_layout(np.random.default_rng(seed), n_fillets, belt_x_range=tuple(rig.belt_x_range),
                      contaminated_fraction=0.6, category_weights=w)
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


if __name__ == "__main__":
    with threadpool_limits(1):
        if len(sys.argv) > 2 and sys.argv[1] == "--eval":
            seed = int(sys.argv[sys.argv.index("--seed") + 1]) if "--seed" in sys.argv else 100
            evaluate_many(int(sys.argv[2]), seed=seed)
        else:
            main(int(sys.argv[1]) if len(sys.argv) > 1 else 12)
