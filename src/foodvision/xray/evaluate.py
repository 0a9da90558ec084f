"""Score inspector output against the simulator's truth (never used by the pipeline itself).

A contaminant counts as detected when a detection of the product it is in
overlaps it: its centre (tick, detector pixel) lies inside the detection's
bounding box grown by ``tol_ticks`` / ``tol_px``.  Products are matched to
true fillets by tick overlap.  A clean fillet (no contaminant) that is
rejected is a false-positive fillet.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["SIZE_BINS_MM", "evaluate", "load_truth"]

#: Size bins (largest dimension, mm) reported per category.
SIZE_BINS_MM = {
    "bone": [(1.0, 2.0), (2.0, 3.0), (3.0, 5.0), (5.0, 10.0), (10.0, 20.0)],
    "metal": [(0.5, 1.0), (1.0, 2.0), (2.0, 3.0)],
    "glass": [(1.0, 2.0), (2.0, 3.0), (3.0, 5.0)],
    "stone": [(2.0, 3.0), (3.0, 4.0), (4.0, 6.0)],
    "plastic": [(2.0, 3.0), (3.0, 5.0), (5.0, 10.0)],
}


def load_truth(path) -> dict:
    """Read ``fillets_truth.json`` (from the recording folder or the file itself)."""
    p = Path(path)
    if p.is_dir():
        p = p / "fillets_truth.json"
    if not p.exists():
        raise FileNotFoundError(f"fillet truth '{p}' does not exist (the simulator writes it beside the recording)")
    return json.loads(p.read_text())


def _covers(det: dict, tick: float, u: float, tol_ticks: float, tol_px: float) -> bool:
    t0, t1, u0, u1 = det["bbox"]
    return (t0 - tol_ticks <= tick <= t1 + tol_ticks) and (u0 - tol_px <= u <= u1 + tol_px)


def _match_products(truth: dict, products: list[dict]) -> dict[int, list[dict]]:
    out: dict[int, list[dict]] = {}
    for f in truth["fillets"]:
        a0, a1 = f["ticks"]
        best = []
        for p in products:
            b0, b1 = p["ticks"]
            o = min(a1, b1) - max(a0, b0)
            if o > 0:
                best.append(p)
        out[f["index"]] = best
    return out


def evaluate(truth: dict, products: list[dict], *, key: str = "detections", decision_key: str = "decision",
             tol_ticks: float = 3.0, tol_px: float = 3.0) -> dict[str, Any]:
    """Recall by category and size, and the false-positive fillet rate.

    Parameters
    ----------
    truth : dict
        :func:`load_truth` output.
    products : list of dict
        ``ProductResult.to_dict()`` of every product.
    key, decision_key : str
        Which detections and decision to score (``"baseline_detections"``,
        ``"baseline_decision"`` for the baseline).

    Returns
    -------
    dict
        ``detection`` {category: {``by_size_mm``: [{min, max, n, detected}],
        ``recall``, ``recall_ge_2mm``, ``n``, ``by_kind``: {kind: {n, detected,
        n_ge_2mm, detected_ge_2mm}}}} (kinds: ``bone_calcified`` / ``bone_partial``
        for bone, the category otherwise), ``fillets``, ``clean_fillets``,
        ``false_positive_fillets`` (rate), ``contaminated_fillets_rejected``
        (rate), ``missed`` (list), ``false_positive_indices``.
    """
    match = _match_products(truth, products)
    det: dict[str, Any] = {}
    missed = []
    per_cat: dict[str, list[tuple[float, bool]]] = {c: [] for c in SIZE_BINS_MM}
    per_kind: dict[str, dict[str, list[tuple[float, bool]]]] = {c: {} for c in SIZE_BINS_MM}
    for f in truth["fillets"]:
        prods = match.get(f["index"], [])
        dets = [d for p in prods for d in p[key]]
        for c in f["contaminants"]:
            hit = any(_covers(d, c["tick"], c["u"], tol_ticks, tol_px) for d in dets)
            per_cat.setdefault(c["category"], []).append((c["size_mm"], hit))
            per_kind.setdefault(c["category"], {}).setdefault(c.get("kind") or c["category"], []).append(
                (c["size_mm"], hit))
            if not hit:
                missed.append({"fillet": f["index"], "category": c["category"], "kind": c.get("kind", ""),
                               "size_mm": round(c["size_mm"], 2), "tick": round(c["tick"], 1), "u": round(c["u"], 1)})
    for cat, items in per_cat.items():
        bins = []
        for lo, hi in SIZE_BINS_MM.get(cat, [(0.0, 1e9)]):
            sel = [h for s, h in items if lo <= s < hi or (hi == SIZE_BINS_MM[cat][-1][1] and s == hi)]
            bins.append({"min": lo, "max": hi, "n": len(sel), "detected": int(sum(sel))})
        ge2 = [h for s, h in items if s >= 2.0]
        rec = (sum(h for _, h in items) / len(items)) if items else None
        kinds = {}
        for kind, its in sorted(per_kind.get(cat, {}).items()):
            k2 = [h for s, h in its if s >= 2.0]
            kinds[kind] = {"n": len(its), "detected": int(sum(h for _, h in its)),
                           "n_ge_2mm": len(k2), "detected_ge_2mm": int(sum(k2))}
        det[cat] = {"by_size_mm": bins, "n": len(items), "recall": rec,
                    "recall_ge_2mm": (sum(ge2) / len(ge2)) if ge2 else None, "by_kind": kinds}
    clean = [f for f in truth["fillets"] if not f["contaminants"]]
    dirty = [f for f in truth["fillets"] if f["contaminants"]]

    def rejected(f):
        return any(p[decision_key] == "reject" for p in match.get(f["index"], []))

    fp = [f["index"] for f in clean if rejected(f)]
    tp = [f["index"] for f in dirty if rejected(f)]
    unmatched = [f["index"] for f in truth["fillets"] if not match.get(f["index"])]
    return {"detection": det, "fillets": len(truth["fillets"]), "clean_fillets": len(clean),
            "false_positive_fillets": (len(fp) / len(clean)) if clean else 0.0,
            "contaminated_fillets_rejected": (len(tp) / len(dirty)) if dirty else None,
            "false_positive_indices": fp, "missed": missed, "unmatched_fillets": unmatched,
            "n_products": len(products)}
