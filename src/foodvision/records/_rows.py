"""Rows of the ``decisions`` table from the records a line's observers receive."""

from __future__ import annotations

import math
from typing import Any

from foodvision.records._reasons import reason_key

#: detections kept per poultry product in the summary (the strongest first)
MAX_DETECTIONS = 20


def _clean(v: Any) -> Any:
    """JSON-safe copy: non-finite floats -> None, numpy scalars -> Python, tuples -> lists."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        try:
            v = v.item()
        except (TypeError, ValueError):
            pass
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return v


def _score(s: Any) -> float | None:
    if s is None:
        return None
    s = float(s)
    return round(s, 6) if math.isfinite(s) else None


def walnut_row(d: Any, run_id: str, t_ms: int) -> dict[str, Any]:
    """Row of one :class:`foodvision.sorter.pipeline.Decision` (its audit record's fields)."""
    return {"run_id": run_id, "item_id": int(d.fragment_id), "encoder_tick": int(round(d.centroid[0])),
            "t_ms": int(t_ms), "decision": str(d.decision), "reason": str(d.reason), "reason_key": reason_key(d.reason),
            "score": _score(d.score), "latency_ms": round(float(d.latency_ms), 3),
            "detections": _clean({"tick0": d.tick0, "tick1": d.tick1, "col0": d.col0, "col1": d.col1,
                                  "area_px": d.area_px, "parts": d.parts,
                                  "part_scores": [_score(s) for s in (d.part_scores or [])],
                                  "late": bool(d.late), "flags": list(d.flags or [])}),
            "crop": None}


def poultry_row(p: dict[str, Any], run_id: str, t_ms: int) -> dict[str, Any]:
    """Row of one poultry ``ProductResult.to_dict()`` (the crop path is relative to the run's output folder)."""
    dets = sorted(p.get("detections") or [], key=lambda d: -float(d.get("score") or 0.0))
    reason = "; ".join(p.get("reasons") or [])
    return {"run_id": run_id, "item_id": int(p["index"]), "encoder_tick": int(p["ticks"][0]), "t_ms": int(t_ms),
            "decision": str(p["decision"]), "reason": reason, "reason_key": reason_key(reason),
            "score": _score(dets[0]["score"]) if dets else None, "latency_ms": None,
            "detections": _clean({"n": len(dets), "ticks": p.get("ticks"), "u_range": p.get("u_range"),
                                  "bad_ticks": p.get("bad_ticks"),
                                  "items": [{k: d.get(k) for k in ("score", "size_mm", "contrast", "along_mm",
                                                                   "across_mm", "bbox")}
                                            for d in dets[:MAX_DETECTIONS]]}),
            "crop": f"crops/{p['crop']}" if p.get("crop") else None}


def decision_row(rec: Any, run_id: str, t_ms: int) -> dict[str, Any]:
    """Row of either kind of record (a walnut Decision object or a poultry product dict)."""
    if isinstance(rec, dict):
        return poultry_row(rec, run_id, t_ms)
    return walnut_row(rec, run_id, t_ms)


clean = _clean
