"""Compensated vs X-ray-only detection on the twin's realistic products (folds, overlaps, edges, layers).

The same detector (the inspector's whitened matched filter and random-field threshold,
``InspectorConfig().detector``) on three residual images of the same products
(:func:`foodvision.sim.poultry.study.score_pass`):

* ``compensated``: ``A - f_XL(D)`` from the laser range (the inspector);
* ``baseline_median``: the inspector's X-ray-only baseline, a separable 15-pixel median background;
* ``baseline_robust``: the best X-ray-only background here (:func:`foodvision.xray.xonly.estimate_background`:
  grey opening wider than any contaminant, de-biased, outliers replaced, edge-keeping separable median, two
  rounds; level-dependent noise with an edge term).

Prints, per method and for all / hard (fold, overlap or steep edge) / plain products: the ROC area of
product rejects (contaminated vs clean, by the strongest z / t), clean products rejected and recall by
contaminant group at the default threshold (z / t >= 1) and at matched false-positive rates (the cut that
rejects at most 0 %, 3 % and 5 % of all clean products).

Run: ``python benchmarks/bench_compensation.py [n_fillets] [seed] [--json OUT]`` (default 40 products, seed 11).
``python benchmarks/bench_compensation.py --design [n_fillets] [seed]`` prints the dose table instead (what
``foodvision rig design`` prints: detector and ideal observer at 0.25x-4x the default tube current).
"""

from __future__ import annotations

import sys
import tempfile
import time

import numpy as np

GROUPS = ("bone_ge_2mm", "bone_calcified_ge_2mm", "bone_partial_ge_2mm", "bone_elongated_ge_2mm", "metal",
          "glass", "stone", "plastic")


def _cell(v) -> str:
    return f"{v[0]}/{v[1]}" if v and v[1] else "-"


def run(n_fillets: int = 40, seed: int = 11) -> dict:
    from foodvision.sim.poultry import make_layout
    from foodvision.sim.poultry.study import inspect_pass, roc_table, score_pass
    from foodvision.sim.rig import default_rig

    rig = default_rig()
    lay = make_layout(np.random.default_rng(seed), n_fillets, belt_x_range=tuple(rig.belt_x_range),
                      pitch_mm=rig.pitch_mm)
    t0 = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        products, truth = inspect_pass(lay, rig, seed + 1, tmp)
        scores = score_pass(products, truth, tmp, pitch_mm=rig.pitch_mm)
    table = roc_table(scores, fp_rates=(0.0, 0.03, 0.05))
    return {"n_fillets": n_fillets, "seed": seed, "cpu_seconds": round(time.process_time() - t0, 1),
            "photons": rig.xray.photons_per_pixel_line(), "table": table, "scores": scores}


def print_table(res: dict) -> None:
    t = res["table"]
    ph = res["photons"]
    print(f"{res['n_fillets']} products, seed {res['seed']}, {ph['kvp']:g} kV {ph['tube_current_ma']:g} mA, "
          f"{ph['absorbed_through_belt']:.0f} photons per pixel and line; CPU {res['cpu_seconds']} s")
    head = "| method | subset | clean / contaminated | AUC | operating point | cut z/t | clean rejected | " + \
        " | ".join(GROUPS) + " |"
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    for meth, by in t.items():
        for sub, row in by.items():
            for op in ("default", "fp_0", "fp_0.03", "fp_0.05"):
                r = row[op]
                fp = r["false_positive_products"]
                cells = " | ".join(_cell(r["recall"].get(g)) for g in GROUPS)
                print(f"| {meth} | {sub} | {row['clean_products']} / {row['contaminated_products']} | "
                      f"{row['auc']:.3f} | {op} | {r['cut']:.3f} | {'-' if fp is None else f'{fp:.3f}'} | {cells} |")


def design(n_fillets: int = 10, seed: int = 0) -> None:
    from foodvision.rig.cli import _design_table
    from foodvision.sim.poultry.study import dose_design
    from foodvision.sim.rig import default_rig

    t0 = time.process_time()
    d = dose_design(default_rig(), n_fillets=n_fillets, seed=seed)
    print("\n".join(_design_table(d)))
    print(f"CPU {time.process_time() - t0:.1f} s")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if "--design" in sys.argv:
        design(int(args[0]) if args else 10, int(args[1]) if len(args) > 1 else 0)
        sys.exit(0)
    out = sys.argv[sys.argv.index("--json") + 1] if "--json" in sys.argv else None
    if out:
        args = [a for a in args if a != out]
    n = int(args[0]) if args else 40
    s = int(args[1]) if len(args) > 1 else 11
    res = run(n, s)
    print_table(res)
    if out:
        from foodvision.io.atomic import atomic_write_json

        atomic_write_json(out, res, overwrite=True)
