"""HTML report of an inspection run: summary tables and fig. 4.20-like panels of the worst cases.

Each case shows, on the detector grid (ticks down, detector pixels across):
the X-ray attenuation, the fused range (path length D), the thickness-
compensated image and the detector's z field (whitened matched filter, colour
scale +-threshold) with the detections (cyan boxes) and, when truth is
available, the true contaminants (green circles), and the baseline residual
with its detections (blue).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from foodvision.report.html import HtmlReport

__all__ = ["detection_rows", "write_report", "case_figure"]


def detection_rows(detection: dict[str, Any]) -> list[list[Any]]:
    """Table rows (category, size bin, n, detected, recall) from an ``evaluate()["detection"]``."""
    rows = []
    for cat, d in detection.items():
        for b in d["by_size_mm"]:
            rec = (b["detected"] / b["n"]) if b["n"] else float("nan")
            rows.append([cat, f"{b['min']:g}-{b['max']:g}", b["n"], b["detected"], rec])
    return rows


def case_figure(crop: dict, product: dict, truth_fillet: dict | None, first_tick: int = 0, title: str = ""):
    """Matplotlib figure of one product: X-ray, range, compensated + detections, baseline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    A, D, R, B = crop["A"], crop["D"], crop["residual"], crop["baseline"]
    t0, u0 = int(crop["tick0"]), int(crop["u0"])
    Z = crop.get("z")
    fig, axs = plt.subplots(1, 5 if Z is not None else 4, figsize=(16 if Z is not None else 13, 4.2), sharey=True)
    ext = [u0 - 0.5, u0 + A.shape[1] - 0.5, t0 + A.shape[0] - 0.5, t0 - 0.5]
    panels = [(A, "X-ray attenuation -ln(I/I0)", "gray_r", None), (D, "range: path length D (mm)", "viridis", None),
              (R, "compensated A - f_XL(D)", "magma", (-0.03, 0.15))]
    thr = float(crop.get("threshold", np.nan)) if Z is not None else np.nan
    if Z is not None:
        panels.append((np.asarray(Z, np.float32), f"detector z (whitened matched filter), t = {thr:.2f}", "RdBu_r",
                       (-(thr if thr == thr else 5.0), thr if thr == thr else 5.0)))
    panels.append((B, "baseline: A - X-ray background", "magma", (-0.03, 0.15)))
    for ax, (img, ttl, cmap, lim) in zip(axs, panels):
        kw = {"vmin": lim[0], "vmax": lim[1]} if lim else {}
        ax.imshow(np.nan_to_num(img), cmap=cmap, extent=ext, aspect="auto", interpolation="nearest", **kw)
        ax.set_title(ttl, fontsize=9)
        ax.set_xlabel("detector pixel u'")
    axs[0].set_ylabel("encoder tick")
    det_axes = [axs[2], axs[3]] if Z is not None else [axs[2]]
    boxes = [(d, ax, "cyan") for d in product.get("detections", []) for ax in det_axes]
    boxes += [(d, axs[-1], "deepskyblue") for d in product.get("baseline_detections", [])]
    for d, ax, col in boxes:
        a0, a1, b0, b1 = d["bbox"]
        ax.add_patch(Rectangle((b0 - 1.5, a0 - 1.5), b1 - b0 + 3, a1 - a0 + 3, fill=False, ec=col, lw=1.2))
    if truth_fillet:
        for c in truth_fillet["contaminants"]:
            for ax in axs[:len(det_axes) + 2]:
                ax.add_patch(Circle((c["u"], c["tick"] - first_tick), 6, fill=False, ec="lime", lw=1.0))
            axs[2].annotate(f"{c['category']} {c['size_mm']:.1f}", (c["u"] + 7, c["tick"] - first_tick), color="lime",
                            fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def write_report(folder, summary: dict, products: list[dict], crops_dir=None, truth: dict | None = None,
                 cases: list[tuple[int, str]] | None = None) -> Path:
    """Write ``folder/index.html``.

    Parameters
    ----------
    folder : path-like
    summary : dict
        The ``rig inspect --json`` output.
    products : list of dict
        Per-product results.
    crops_dir : path-like, optional
        Where the product crops are.
    truth : dict, optional
        Fillet truth (for markers).
    cases : list of (product index, reason), optional
        Products to draw (default: chosen by :func:`worst_cases` in the CLI).
    """
    rep = HtmlReport(folder, "Thickness-compensated contaminant detection")
    rep.paragraph(f"{summary.get('fillets')} fillets, belt speed {summary.get('belt_speed_m_s')} m/s, "
                  f"realtime factor {summary.get('realtime_factor')}; false-positive fillets "
                  f"{summary.get('false_positive_fillets')} (baseline "
                  f"{summary.get('baseline_uncompensated', {}).get('false_positive_fillets')}).")
    hdr = ["category", "size (mm)", "n", "detected", "recall"]
    rep.heading("Compensated (range-based f_XL)")
    rep.table(hdr, detection_rows(summary["detection"]))
    if summary["baseline_uncompensated"]["detection"] is not None:
        rep.heading("Baseline: uncompensated X-ray with an X-ray-only background")
        rep.table(hdr, detection_rows(summary["baseline_uncompensated"]["detection"]))
    if summary.get("f_xl"):
        rep.paragraph("f_XL(D) = " + " + ".join(f"{c:.4g} D^{k}" for k, c in enumerate(summary["f_xl"]["coef"]))
                      + f" (robust scale {summary['f_xl'].get('scale', float('nan')):.4g})")
    rep.heading("Worst cases (fig. 4.20 style)")
    first = 0  # product and truth ticks are both segment-relative
    bymatch = {}
    if truth:
        for f in truth["fillets"]:
            for p in products:
                if min(f["ticks"][1], p["ticks"][1]) - max(f["ticks"][0], p["ticks"][0]) > 0:
                    bymatch[p["index"]] = f
    for idx, why in (cases or [])[:6]:
        p = next((q for q in products if q["index"] == idx), None)
        if p is None or not p.get("crop") or crops_dir is None:
            rep.paragraph(f"product {idx}: {why} (no crop saved)")
            continue
        with np.load(Path(crops_dir) / p["crop"]) as z:
            crop = {k: z[k] for k in z.files}
        fig = case_figure(crop, p, bymatch.get(idx), first, f"product {idx}: {why}")
        rep.figure(fig, f"case_{idx:05d}", f"product {idx}: {why}; decision {p['decision']}, "
                                          f"baseline {p['baseline_decision']}")
    return rep.write()
