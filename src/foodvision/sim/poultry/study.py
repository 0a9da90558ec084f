"""Studies of the inspection on the twin: compensated vs X-ray-only baselines, and the dose budget.

Both drive the twin (the truth is known) and the real inspector (:class:`foodvision.xray.pipeline.Inspector`):

* :func:`score_pass` -- every product's strongest detector statistic ``z / t`` (``t`` the detector's
  random-field threshold at ``false_alarm_rate``) and every contaminant's (the largest ``z / t`` within
  3 ticks / 3 pixels of it) for three methods on the same product images: ``compensated`` (the
  inspector's residual ``A - f_XL(D)``), ``baseline_median`` (the inspector's baseline: a separable
  15-pixel median of the attenuation) and ``baseline_robust`` (the best X-ray-only background here,
  :func:`foodvision.xray.xonly.estimate_background`: a grey opening wider than any contaminant,
  de-biased, outliers replaced, a separable median that keeps steps; level-dependent noise), all with the
  same matched filter and threshold (``InspectorConfig().detector``); and ``compensated_local``: the
  compensated residual minus its own robust local background (the same estimator), which removes the
  smooth offsets the range cannot see (fat, a fold's air gap, a belt seam).  :func:`roc_table` turns them into
  ROC figures and recall at matched false-positive rates.
* :func:`dose_design` -- detector recall of bone >= 2 mm (by kind) and clean-product false positives at
  several tube currents, with the ideal-observer bound (:func:`ideal_snr`) on the same bones.

Analysis only: the truth is read here, never by the pipeline.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import ndtr

from foodvision.sim.poultry.fillet_pass import iter_fillet_pass
from foodvision.sim.poultry.phantom import FilletLayout, make_layout
from foodvision.sim.poultry.xray_lines import render_xray_lines

__all__ = ["METHODS", "inspect_pass", "score_pass", "roc_table", "ideal_snr", "dose_design", "HARD_FEATURES"]

#: The three ways to get a residual image from the same product.
METHODS = ("compensated", "compensated_local", "baseline_median", "baseline_robust")

#: Product features that make the background hard (``features`` of the truth).
HARD_FEATURES = ("fold", "overlap", "steep_edge")

_TOL_TICKS = 3
_TOL_PX = 3


def inspect_pass(layout: FilletLayout, rig, seed: int, workdir, config=None, profiles_cache: dict | None = None):
    """Run the inspector over the twin's pass of ``layout``; every product's crop is kept in ``workdir``.

    Returns ``(products, truth)``: ``ProductResult.to_dict()`` of every product and the layout's truth.
    """
    from threadpoolctl import threadpool_limits

    from foodvision.xray.config import InspectorConfig
    from foodvision.xray.pipeline import Inspector
    from foodvision.xray.range import RangeMapper, load_rig_luts
    from foodvision.xray.run import belt_pixel_mm
    from foodvision.xray.source import IterSource

    cfg = dataclasses.replace(config or InspectorConfig(), save_crops="all")
    truth_rig = rig.truth()
    luts, info = load_rig_luts(truth_rig)
    mapper = RangeMapper(luts, info["n_pixels"])
    src = IterSource(iter_fillet_pass(layout, rig, seed=seed, block=256, profiles_cache=profiles_cache),
                     layout.n_ticks)
    insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=belt_pixel_mm(truth_rig["xray"]),
                     config=cfg, crops_dir=Path(workdir))
    with threadpool_limits(1):
        products = [r.to_dict() for r in insp.run(src)]
    return products, layout.truth(rig.xray)


def _fields(crop, cfg, pitch_mm: float, pixel_mm: float) -> dict[str, np.ndarray]:
    """``z / t`` of each method over one product crop (0 outside the searched pixels)."""
    from foodvision.xray.detection import detect_contaminants
    from foodvision.xray.noise import fit_noise_model
    from foodvision.xray.product import eroded
    from foodvision.xray.range import UNKNOWN
    from foodvision.xray.xonly import estimate_background, local_noise

    A = np.asarray(crop["A"], np.float64)
    out = {}
    if "z" in crop and np.isfinite(float(crop["threshold"])):
        out["compensated"] = np.nan_to_num(np.asarray(crop["z"], np.float64)) / float(crop["threshold"])
    else:
        out["compensated"] = np.zeros(A.shape)
    mask = np.isfinite(A) & (np.nan_to_num(A) > cfg.object_attenuation)
    Ab = np.where(mask, A, 0.0)
    vb = mask & eroded(mask, cfg.rim_px)
    geometry = dict(pitch_mm=pitch_mm, pixel_mm=pixel_mm, return_field=True)
    if vb.sum() < 200:
        out["baseline_median"] = out["baseline_robust"] = out["compensated_local"] = np.zeros(A.shape)
        return out
    rb = np.asarray(crop["baseline"], np.float64)
    sig_b, _ = fit_noise_model(rb, np.exp(-(Ab - rb)), vb)
    _, info = detect_contaminants(rb, sig_b, vb, cfg.detector, **geometry)
    out["baseline_median"] = np.where(vb, info["z"], 0.0) / info["threshold"]
    bg, outl = estimate_background(Ab, max_width_px=4.0 / pixel_mm)
    sig = local_noise(Ab, bg, outl | ~mask, edge_px=1.0)
    ok = vb & (sig > 0)
    _, info = detect_contaminants(Ab - bg, np.where(ok, sig, 1.0), ok, cfg.detector, **geometry)
    out["baseline_robust"] = np.where(ok, info["z"], 0.0) / info["threshold"]
    # compensated, then the robust local background of the compensated residual (smooth offsets of fat, a
    # fold's gap or a belt seam that the range cannot see; the steep structure is already compensated)
    D = np.asarray(crop["D"], np.float64)
    F = np.asarray(crop["flag"])
    rc = np.nan_to_num(np.asarray(crop["residual"], np.float64))
    inside = (np.nan_to_num(D) > cfg.object_mm) & mask
    vc = (F != UNKNOWN) & np.isfinite(A) & np.isfinite(D) & (np.nan_to_num(D) > cfg.d_min_mm) & eroded(inside,
                                                                                                    cfg.rim_px)
    if vc.sum() < 200:
        out["compensated_local"] = np.zeros(A.shape)
        return out
    # outside the searched pixels the background is the residual's median (no rim step)
    rz = np.where(vc, rc, float(np.median(rc[vc])))
    bgc, outc = estimate_background(rz, max_width_px=4.0 / pixel_mm)
    pseudo = np.where(vc, A - rc, 0.0)
    sig_c, _ = fit_noise_model(rz - bgc, np.exp(-pseudo), vc, pseudo, cfg.registration_px)
    _, info = detect_contaminants(rz - bgc, sig_c, vc, cfg.detector, **geometry)
    out["compensated_local"] = np.where(vc, info["z"], 0.0) / info["threshold"]
    return out


def score_pass(products: list[dict], truth: dict, workdir, config=None, *, pitch_mm: float = 0.4,
               pixel_mm: float = 700 / 1900) -> dict[str, Any]:
    """Per fillet and per contaminant, the strongest ``z / t`` of every method (:data:`METHODS`).

    Returns ``{"fillets": [{index, clean, features, m: {method: max z/t}}], "contaminants": [{fillet,
    category, kind, size_mm, features, zt: {method: local max z/t}}]}``; a detection at the default
    threshold is ``z / t >= 1``.
    """
    from foodvision.xray.config import InspectorConfig
    from foodvision.xray.evaluate import _match_products

    cfg = config or InspectorConfig()
    match = _match_products(truth, products)
    fl, cs = [], []
    for f in truth["fillets"]:
        m = dict.fromkeys(METHODS, 0.0)
        local = [dict.fromkeys(METHODS, 0.0) for _ in f["contaminants"]]
        for p in match.get(f["index"], []):
            if not p.get("crop"):
                continue
            with np.load(Path(workdir) / p["crop"]) as z:
                crop = {k: z[k] for k in z.files}
            fields = _fields(crop, cfg, pitch_mm, pixel_mm)
            t0, u0 = int(crop["tick0"]), int(crop["u0"])
            for meth, zt in fields.items():
                m[meth] = max(m[meth], float(zt.max()))
                for loc, c in zip(local, f["contaminants"]):
                    i, j = int(round(c["tick"])) - t0, int(round(c["u"])) - u0
                    win = zt[max(0, i - _TOL_TICKS):max(0, i + _TOL_TICKS + 1),
                             max(0, j - _TOL_PX):max(0, j + _TOL_PX + 1)]
                    if win.size:
                        loc[meth] = max(loc[meth], float(win.max()))
        feats = f.get("features", {})
        fl.append({"index": f["index"], "clean": not f["contaminants"], "features": feats, "m": m})
        for loc, c in zip(local, f["contaminants"]):
            cs.append({"fillet": f["index"], "category": c["category"], "kind": c.get("kind") or c["category"],
                       "size_mm": c["size_mm"], "features": feats, "zt": loc})
    return {"fillets": fl, "contaminants": cs}


def _hard(features: dict) -> bool:
    return any(bool(features.get(k)) for k in HARD_FEATURES)


def _auc(pos: np.ndarray, neg: np.ndarray) -> float:
    if not len(pos) or not len(neg):
        return float("nan")
    gt = (pos[:, None] > neg[None, :]).mean()
    eq = (pos[:, None] == neg[None, :]).mean()
    return float(gt + 0.5 * eq)


def _threshold_at(clean_m: np.ndarray, fp_rate: float) -> float:
    """Smallest z/t cut with at most ``floor(fp_rate * n)`` clean products above it."""
    s = np.sort(clean_m)[::-1]
    k = int(math.floor(fp_rate * len(s) + 1e-9))
    return float(s[k] * (1 + 1e-9) + 1e-12) if k < len(s) else 0.0


def _groups(c: dict) -> list[str]:
    g = [c["category"]]
    if c["category"] == "bone" and c["size_mm"] >= 2.0:
        g += ["bone_ge_2mm", c["kind"] + "_ge_2mm"]
    return g


def roc_table(scores: dict, fp_rates=(0.0, 0.03)) -> dict[str, Any]:
    """ROC of product rejects and per-contaminant recall at matched false-positive rates, per method.

    For each method and subset (``all`` products, ``hard``: with a fold, overlap or steep edge, ``plain``):
    ``auc`` (contaminated vs clean products by their strongest z/t), ``default`` (at z/t >= 1: clean
    products rejected, recall by group) and, for each rate in ``fp_rates``, the cut that rejects at most
    that share of all clean products and the recall by group there.  Groups: the categories,
    ``bone_ge_2mm`` and ``bone_<kind>_ge_2mm``.
    """
    fl, cs = scores["fillets"], scores["contaminants"]
    out: dict[str, Any] = {}
    subsets = {"all": lambda f: True, "hard": _hard, "plain": lambda f: not _hard(f)}
    for meth in METHODS:
        clean_all = np.array([f["m"][meth] for f in fl if f["clean"]])
        cuts = {"default": 1.0}
        for r in fp_rates:
            cuts[f"fp_{r:g}"] = _threshold_at(clean_all, r) if len(clean_all) else 1.0
        res = {}
        for sname, sel in subsets.items():
            clean = np.array([f["m"][meth] for f in fl if f["clean"] and sel(f["features"])])
            dirty = np.array([f["m"][meth] for f in fl if not f["clean"] and sel(f["features"])])
            row = {"clean_products": len(clean), "contaminated_products": len(dirty), "auc": _auc(dirty, clean)}
            for cname, cut in cuts.items():
                rec: dict[str, list] = {}
                for c in cs:
                    if not sel(c["features"]):
                        continue
                    for g in _groups(c):
                        rec.setdefault(g, []).append(c["zt"][meth] >= cut)
                row[cname] = {"cut": round(cut, 4),
                              "false_positive_products": (float((clean >= cut).mean()) if len(clean) else None),
                              "recall": {g: [int(sum(v)), len(v)] for g, v in sorted(rec.items())}}
            res[sname] = row
        out[meth] = res
    return out


# ----------------------------------------------------------------------------- ideal observer
def ideal_snr(layout: FilletLayout, rig, min_size_mm: float = 2.0) -> list[dict]:
    """The ideal observer's SNR of every bone >= ``min_size_mm`` at the rig's dose.

    For each bone the twin renders the noise-free lines around it with and without it; ``s = A_with -
    A_without`` (``A = -ln`` of the energy-integrated signal, detector blur included) is the bone's exact
    projected signal, and an observer that knows it (the matched filter of ``s``, whitened by the photon
    noise ``sigma^2 = 1 / (N_eq T)`` with ``N_eq`` the open beam's equivalent quanta) has
    ``SNR = sqrt(sum s^2 / sigma^2)``.  Photon-limited: the SNR scales as the square root of the dose.
    """
    xs = rig.xray
    ph = xs.physics()
    n = xs.n_pixels
    one, zero = np.ones(n), np.zeros(n)
    neq = ph.photons()["equivalent_quanta_through_belt"]
    s_flat = float(ph.flat.sum())
    rng = np.random.default_rng(0)
    out = []
    for f in layout.fillets:
        for ci, c in enumerate(f.contaminants):
            if c.category != "bone" or c.size_mm < min_size_mm:
                continue
            ext = c.half_extent()
            kc = -c.center[2] / layout.pitch_mm
            k0 = max(0, int(math.floor(kc - ext[2] / layout.pitch_mm)) - 4)
            k1 = min(layout.n_ticks, int(math.ceil(kc + ext[2] / layout.pitch_mm)) + 5)
            g = copy.copy(f)
            g.contaminants = [c]
            h = copy.copy(f)
            h.contaminants = []
            lw = FilletLayout(fillets=[g], pitch_mm=layout.pitch_mm, n_ticks=layout.n_ticks, seams=layout.seams)
            lo = FilletLayout(fillets=[h], pitch_mm=layout.pitch_mm, n_ticks=layout.n_ticks, seams=layout.seams)
            sw = render_xray_lines(lw, xs, k0, k1, rng, gain_adu_px=one, dark_px=zero, noise=False)["adu"]
            so = render_xray_lines(lo, xs, k0, k1, rng, gain_adu_px=one, dark_px=zero, noise=False)["adu"]
            s = np.log(so) - np.log(sw)
            var = s_flat / (neq * so)
            out.append({"fillet": f.index, "index": ci, "kind": c.kind, "size_mm": c.size_mm,
                        "snr": float(np.sqrt(np.sum(s * s / var)))})
    return out


# ----------------------------------------------------------------------------- dose budget
def _level_rig(rig, current_ma: float):
    """The rig at another tube current; the ADC gain lowered so the open beam stays below ~60 % of full scale."""
    xs = rig.xray
    flat = xs.physics().flat.sum() * current_ma / xs.tube_current_ma
    gain = min(float(xs.gain_adu), 0.6 * 65535.0 / max(flat, 1.0))
    return dataclasses.replace(rig, xray=dataclasses.replace(xs, tube_current_ma=float(current_ma), gain_adu=gain))


def dose_design(rig, n_fillets: int = 6, seed: int = 0, currents_ma=None, config=None,
                progress=None) -> dict[str, Any]:
    """Recall of bone >= 2 mm and clean false positives against dose, with the ideal-observer bound.

    Parameters
    ----------
    rig : RigDescription
        The line; its tube current is varied (``currents_ma``, default 0.25x-4x the rig's in 5 steps).
    n_fillets : int
        Products of the pass (the default product mix; every level sees the same products).
    seed : int
        Layout seed; the noise of level i uses ``seed + 1 + i``.
    config : InspectorConfig, optional
    progress : callable(done, total), optional

    Returns
    -------
    dict
        ``levels`` [{``photons_per_pixel_line``, ``equivalent_quanta``, ``tube_current_ma``,
        ``tdi_stages_equivalent``, ``belt_speed_m_s_equivalent``, ``recall_ge_2mm`` {all, calcified,
        partial, elongated}, ``ideal_recall_ge_2mm`` (same keys), ``n_ge_2mm`` (same keys),
        ``false_positive_fillets``, ``clean_fillets``}], ``reaches_0_99`` (the first level with
        ``recall_ge_2mm.all >= 0.99`` at <= 3 % false positives, or None), ``fillets``, ``seed``,
        ``default_tube_current_ma``.
    """
    from foodvision.xray.evaluate import evaluate

    if int(n_fillets) < 1:
        raise ValueError(f"n_fillets must be >= 1, got {n_fillets}")
    base_i = float(rig.xray.tube_current_ma)
    currents = list(currents_ma) if currents_ma is not None else [base_i * k for k in (0.25, 0.5, 1.0, 2.0, 4.0)]
    if len(currents) < 1 or any(not (math.isfinite(float(c)) and c > 0) for c in currents):
        raise ValueError(f"currents_ma must be tube currents > 0 mA, got {currents}")
    rng = np.random.default_rng(seed)
    layout = make_layout(rng, int(n_fillets), belt_x_range=tuple(rig.belt_x_range), pitch_mm=rig.pitch_mm,
                         contaminated_fraction=0.5, category_weights={"bone": 0.7, "metal": 0.075,
                                                                      "glass": 0.075, "stone": 0.075,
                                                                      "plastic": 0.075})
    base_ph = rig.xray.photons_per_pixel_line()
    snr0 = ideal_snr(layout, rig)
    kinds = {"calcified": "bone_calcified", "partial": "bone_partial", "elongated": "bone_elongated"}
    cache: dict = {}
    levels = []
    for li, cur in enumerate(currents):
        lr = _level_rig(rig, float(cur))
        ph = lr.xray.photons_per_pixel_line()
        with tempfile.TemporaryDirectory() as tmp:
            products, truth = inspect_pass(layout, lr, seed + 1 + li, tmp, config, profiles_cache=cache)
        ev = evaluate(truth, products)
        bone = ev["detection"].get("bone", {})
        bk = bone.get("by_kind", {})
        rec = {"all": bone.get("recall_ge_2mm")}
        nn = {"all": sum(v.get("n_ge_2mm", 0) for v in bk.values())}
        for key, kind in kinds.items():
            d = bk.get(kind, {})
            rec[key] = (d["detected_ge_2mm"] / d["n_ge_2mm"]) if d.get("n_ge_2mm") else None
            nn[key] = int(d.get("n_ge_2mm", 0))
        # ideal observer on the same bones, at the threshold the detector used on their product
        thr = {}
        for p in products:
            for f in truth["fillets"]:
                a0, a1 = f["ticks"]
                if min(a1, p["ticks"][1]) - max(a0, p["ticks"][0]) > 0 and p.get("threshold") is not None:
                    thr[f["index"]] = max(thr.get(f["index"], 0.0), float(p["threshold"]))
        t_med = float(np.median(list(thr.values()))) if thr else 5.0
        scale = math.sqrt(ph["equivalent_quanta_through_belt"] / base_ph["equivalent_quanta_through_belt"])
        pk: dict[str, list] = {"all": []}
        for b in snr0:
            p_det = float(ndtr(b["snr"] * scale - thr.get(b["fillet"], t_med)))
            pk["all"].append(p_det)
            for key, kind in kinds.items():
                if b["kind"] == kind:
                    pk.setdefault(key, []).append(p_det)
        ideal = {k: (float(np.mean(pk[k])) if pk.get(k) else None) for k in ("all", *kinds)}
        rel = ph["absorbed_through_belt"] / base_ph["absorbed_through_belt"]
        levels.append({"photons_per_pixel_line": round(ph["absorbed_through_belt"], 1),
                       "equivalent_quanta": round(ph["equivalent_quanta_through_belt"], 1),
                       "tube_current_ma": round(float(cur), 4),
                       "tdi_stages_equivalent": round(rel, 3),
                       "belt_speed_m_s_equivalent": round(rig.pitch_mm / rig.xray.line_time_ms / rel, 4),
                       "recall_ge_2mm": rec, "ideal_recall_ge_2mm": ideal, "n_ge_2mm": nn,
                       "false_positive_fillets": ev["false_positive_fillets"], "clean_fillets": ev["clean_fillets"],
                       "missed_bones": [m for m in ev["missed"] if m["category"] == "bone" and m["size_mm"] >= 2.0]})
        if progress is not None:
            progress(li + 1, len(currents))
    reach = None
    for lv in levels:
        r, fp = lv["recall_ge_2mm"]["all"], lv["false_positive_fillets"]
        if r is not None and r >= 0.99 and fp is not None and fp <= 0.03:
            reach = lv
            break
    return {"levels": levels, "reaches_0_99": reach, "fillets": int(n_fillets), "seed": int(seed),
            "default_tube_current_ma": base_i, "kvp": rig.xray.kvp}


def design_figure(d: dict):
    """The dose curve: bone >= 2 mm recall (detector and ideal observer, by kind) and false positives."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lv = d["levels"]
    x = [v["photons_per_pixel_line"] for v in lv]
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    colours = {"all": "k", "calcified": "tab:blue", "partial": "tab:orange", "elongated": "tab:green"}
    for k, c in colours.items():
        det = [np.nan if v["recall_ge_2mm"][k] is None else v["recall_ge_2mm"][k] for v in lv]
        ide = [np.nan if v["ideal_recall_ge_2mm"][k] is None else v["ideal_recall_ge_2mm"][k] for v in lv]
        ax.plot(x, det, "o-", color=c, label=f"{k}: detector")
        ax.plot(x, ide, "--", color=c, alpha=0.7, label=f"{k}: ideal observer")
    ax.axhline(0.99, color="grey", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("photons absorbed per pixel and line (through the belt)")
    ax.set_ylabel("bone >= 2 mm recall")
    ax.set_ylim(0, 1.02)
    ax2 = ax.twinx()
    ax2.bar(x, [v["false_positive_fillets"] or 0.0 for v in lv], width=[0.15 * v for v in x], color="tab:red",
            alpha=0.25, label="clean products rejected")
    ax2.axhline(0.03, color="tab:red", lw=0.8, ls=":")
    ax2.set_ylim(0, 0.5)
    ax2.set_ylabel("clean products rejected", color="tab:red")
    ax.legend(fontsize=7, loc="lower right", ncol=2)
    ax.set_title(f"dose budget, {d['kvp']:g} kV, {d['fillets']} products (seed {d['seed']})")
    return fig


def write_design_report(d: dict, folder, table_lines: list[str], *, overwrite: bool = False):
    """``design.json``, ``dose.png`` and ``index.html`` (the table and the curve) in ``folder``."""
    from foodvision.io.atomic import atomic_write_json
    from foodvision.report.html import HtmlReport

    folder = Path(folder)
    if (folder / "index.html").exists() and not overwrite:
        raise FileExistsError(f"'{folder / 'index.html'}' exists: pass --force to replace it, or choose another --out")
    rep = HtmlReport(folder, "Dose budget of the X-ray line")
    rep.paragraph("Bone >= 2 mm recall of the detector and of the ideal observer (which knows each bone's "
                  "projected signal) against the photons per pixel and line; clean products rejected.")
    rep.figure(design_figure(d), "dose", "recall and false positives against dose")
    rep.raw("<pre>" + "\n".join(table_lines).replace("&", "&amp;").replace("<", "&lt;") + "</pre>")
    atomic_write_json(folder / "design.json", d, overwrite=True)
    return rep.write()
