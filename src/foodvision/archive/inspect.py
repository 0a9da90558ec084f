"""Inspect many recordings with one calibrated rig and merge the results."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from foodvision._progress import Progress, report

__all__ = ["inspect_archive", "merge_detection"]

logger = logging.getLogger(__name__)


def _inspect_one(index: int, recordings: Sequence[str], rig: dict, out: str, options: dict) -> dict[str, Any]:
    """One task: ``rig inspect`` of recording ``index`` into ``out/<name>`` (runs on a worker)."""
    from threadpoolctl import threadpool_limits

    from foodvision.xray.run import inspect_recording

    rec = Path(recordings[index])
    folder = Path(out) / _folder_name(index, recordings)
    records = None
    db = options.get("db")
    if db is not None:                 # each recording is one run of the results database, written from here
        from foodvision.records.observer import RecordsObserver

        records = RecordsObserver(db["url"], folder / "records-spool.jsonl", line_id=db.get("line_id"),
                                  lot_id=db.get("lot"), product_code=db.get("product_code"), output_dir=folder,
                                  calibration_sha256=db.get("calibration_sha256"))
    try:
        with threadpool_limits(1):
            summary = inspect_recording(rec, rig, folder, config=options["config"],
                                        belt_speed_m_s=options["belt_speed_m_s"], segment=options["segment"],
                                        force=options["force"], report=options["report"],
                                        observers=[records] if records is not None else None,
                                        rig_check=options.get("rig_check", True))
    finally:
        rec_summary = records.close() if records is not None else None
    if rec_summary is not None:
        summary["records"] = rec_summary
    return summary


def _folder_name(index: int, recordings: Sequence[str]) -> str:
    names = [Path(r).name for r in recordings]
    name = names[index]
    return name if names.count(name) == 1 else f"{index:03d}-{name}"


def _add_counts(into: dict[str, Any], det: dict[str, Any]) -> None:
    for cat, d in det.items():
        m = into.setdefault(cat, {"n": 0, "detected": 0, "n_ge_2mm": 0, "detected_ge_2mm": 0, "bins": {},
                                  "kinds": {}})
        m["n"] += d["n"]
        m["detected"] += round(d["recall"] * d["n"]) if d["recall"] is not None else 0
        for b in d["by_size_mm"]:
            nb = m["bins"].setdefault((b["min"], b["max"]), [0, 0])
            nb[0] += b["n"]
            nb[1] += b["detected"]
        for kind, k in d.get("by_kind", {}).items():
            mk = m["kinds"].setdefault(kind, {"n": 0, "detected": 0, "n_ge_2mm": 0, "detected_ge_2mm": 0})
            for f in mk:
                mk[f] += k[f]
            m["n_ge_2mm"] += k["n_ge_2mm"]
            m["detected_ge_2mm"] += k["detected_ge_2mm"]


def merge_detection(detections: Sequence[dict[str, Any] | None]) -> dict[str, Any] | None:
    """Merge the ``detection`` blocks of several inspections by adding their counts.

    Parameters
    ----------
    detections : sequence of dict or None
        ``detection`` of each ``rig inspect`` summary (``None`` for a recording
        without ground truth, skipped).

    Returns
    -------
    dict or None
        The same structure (``by_size_mm``, ``n``, ``recall``, ``recall_ge_2mm``,
        ``by_kind`` per category) computed from the summed counts, so that
        recalls are pooled over all recordings, not averaged; ``None`` if no
        recording had ground truth.
    """
    acc: dict[str, Any] = {}
    seen = False
    for det in detections:
        if det is None:
            continue
        seen = True
        _add_counts(acc, det)
    if not seen:
        return None
    out = {}
    for cat, m in acc.items():
        bins = [{"min": lo, "max": hi, "n": n, "detected": k} for (lo, hi), (n, k) in m["bins"].items()]
        out[cat] = {"by_size_mm": bins, "n": m["n"], "recall": (m["detected"] / m["n"]) if m["n"] else None,
                    "recall_ge_2mm": (m["detected_ge_2mm"] / m["n_ge_2mm"]) if m["n_ge_2mm"] else None,
                    "by_kind": dict(sorted(m["kinds"].items()))}
    return out


def _merge(summaries: list[dict[str, Any]]) -> dict[str, Any]:
    truthful = [s for s in summaries if s.get("detection") is not None]
    clean = sum(int(s.get("clean_fillets") or 0) for s in truthful)
    fp = sum(round(float(s["false_positive_fillets"]) * int(s.get("clean_fillets") or 0)) for s in truthful)
    base = [s["baseline_uncompensated"] for s in truthful]
    fp_base = sum(round(float(b["false_positive_fillets"]) * int(s.get("clean_fillets") or 0))
                  for b, s in zip(base, truthful))
    return {
        "detection": merge_detection([s.get("detection") for s in summaries]),
        "false_positive_fillets": (fp / clean) if clean else (0.0 if truthful else None),
        "clean_fillets": clean,
        "fillets": sum(int(s.get("fillets") or 0) for s in truthful),
        "products": sum(int(s["products"]) for s in summaries),
        "rejected": sum(int(s["rejected"]) for s in summaries),
        "baseline_uncompensated": {"detection": merge_detection([b["detection"] for b in base]),
                                   "false_positive_fillets": (fp_base / clean) if clean else None},
        "audit_ok": all(s["audit"]["ok"] for s in summaries),
    }


def inspect_archive(recordings: Sequence[str | Path], rig_json: str | Path | dict, out: str | Path, *,
                    client: Any = None, config: Any = None, belt_speed_m_s: float = 0.42,
                    segment: str | None = None, force: bool = False, report_html: bool = True,
                    progress: Progress | None = None, db: dict[str, Any] | None = None,
                    rig_check: bool = True) -> dict[str, Any]:
    """Inspect every recording of an archive with one calibrated rig; merge the results.

    Parameters
    ----------
    recordings : sequence of path-like
        Recording folders (each with a fillet pass), as written by ``rig simulate``
        or a line.  On a cluster they are read by the workers at these paths.
    rig_json : path-like or dict
        ``RIG.json``; read and checked once here, then sent once to every worker.
    out : path-like
        Output folder: ``out/<recording name>/`` holds exactly what
        ``rig inspect RECORDING --out out/<recording name>`` writes (audit log,
        crops, ``inspection.json``, report); ``out/archive.json`` the merged
        summary and ``out/index.html`` a report linking them.
    client : distributed.Client, optional
        Run one recording per task on this cluster; default: one after the other here.
    config : InspectorConfig, optional
    belt_speed_m_s, segment, force
        As for :func:`foodvision.xray.run.inspect_recording`.
    report_html : bool
        Write each recording's HTML report and the merged index.
    progress : callable(done, total), optional
        Recordings finished.
    rig_check : bool
        Check that the rig fits each recording before inspecting it (default; a recording it
        does not fit is a failure, the others go on); False skips it (``--no-rig-check``).
    db : dict, optional
        ``{"url", "line_id", "lot", "product_code", "calibration_sha256"}``: every recording is
        also written to this results database (:mod:`foodvision.records`) as one run, from the
        process that inspects it; its ``records`` counts are in its summary.

    Returns
    -------
    dict
        ``recordings`` (each recording's ``rig inspect`` summary, in input order),
        the merged ``detection`` and ``false_positive_fillets`` (pooled counts),
        ``clean_fillets``, ``fillets``, ``products``, ``rejected``,
        ``baseline_uncompensated``, ``audit_ok``, ``failures`` (recordings that
        could not be inspected, by name), ``seconds``, ``workers``.

    Raises
    ------
    ValueError
        No recording, a recording given twice, or a bad rig file.
    FileExistsError
        ``out/archive.json`` exists and ``force`` is false.
    """
    from foodvision.io.atomic import atomic_write_json
    from foodvision.xray.pipeline import InspectorConfig
    from foodvision.xray.range import read_rig_json

    recs = [str(Path(r)) for r in recordings]
    if not recs:
        raise ValueError("recordings: expected at least one recording folder, got none")
    dup = sorted({r for r in recs if recs.count(r) > 1})
    if dup:
        raise ValueError(f"recordings: each recording must be given once; repeated: {', '.join(dup)}")
    rig = read_rig_json(rig_json)       # validated before any output is touched
    out = Path(out)
    merged_file = out / "archive.json"
    if merged_file.exists() and not force:
        raise FileExistsError(f"'{merged_file}' exists: pass --force to replace the results, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    options = {"config": config or InspectorConfig(save_crops="all"), "belt_speed_m_s": float(belt_speed_m_s),
               "segment": segment, "force": bool(force), "report": bool(report_html), "db": db,
               "rig_check": bool(rig_check)}
    t0 = time.perf_counter()
    n = len(recs)
    results: list[Any]
    if client is None:
        results = []
        report(progress, 0, n)
        for i in range(n):
            try:
                results.append(_inspect_one(i, recs, rig, str(out), options))
            except Exception as exc:  # one bad recording: report it by name, inspect the others
                from foodvision.cluster.tasks import TaskFailure

                results.append(TaskFailure(i, repr(recs[i]), f"{type(exc).__name__}: {exc}"))
            report(progress, i + 1, n)
        workers = 1
    else:
        from foodvision.cluster.tasks import map_ordered

        results = map_ordered(client, _inspect_one, range(n), shared=(recs, rig, str(out), options),
                              progress=progress, errors="collect", key="inspect-recording")
        workers = len(client.scheduler_info().get("workers", {}))
    from foodvision.cluster.tasks import TaskFailure

    failures = [{"recording": recs[r.index], "error": r.error} for r in results if isinstance(r, TaskFailure)]
    for f in failures:
        logger.warning("recording %s not inspected: %s", f["recording"], f["error"])
    summaries = [r for r in results if not isinstance(r, TaskFailure)]
    merged = _merge(summaries) if summaries else {"detection": None, "false_positive_fillets": None}
    doc = {"recordings": summaries, **merged, "failures": failures,
           "seconds": round(time.perf_counter() - t0, 3), "workers": workers, "output": str(out)}
    if report_html:
        doc["report"] = str(_write_index(out, doc, recs))
    atomic_write_json(merged_file, doc, overwrite=True)
    return doc


def _write_index(out: Path, doc: dict[str, Any], recs: Sequence[str]) -> Path:
    import html

    from foodvision.report.html import HtmlReport

    rep = HtmlReport(out, "Archive re-inspection")
    rows = []
    for s in doc["recordings"]:
        folder = Path(s["output"]).name
        link = f'<a href="{html.escape(folder)}/report/index.html">{html.escape(folder)}</a>' if s.get("report") \
            else html.escape(folder)
        bone = (s.get("detection") or {}).get("bone", {}).get("recall_ge_2mm")
        rows.append((link, s["products"], s["rejected"], s.get("fillets"), s.get("false_positive_fillets"), bone,
                     "ok" if s["audit"]["ok"] else "BROKEN"))
    rep.heading("Recordings")
    rep.raw("<table><tr>" + "".join(f"<th>{h}</th>" for h in ("recording", "products", "rejected", "fillets",
                                                              "false-positive fillets", "bone recall >= 2 mm",
                                                              "audit log")) + "</tr>"
            + "".join("<tr>" + "".join(f"<td>{v if isinstance(v, str) else _fmt(v)}</td>" for v in r) + "</tr>"
                      for r in rows) + "</table>")
    if doc["failures"]:
        rep.heading("Not inspected")
        rep.table(["recording", "error"], [(f["recording"], f["error"]) for f in doc["failures"]])
    det = doc.get("detection")
    if det:
        from foodvision.xray.report import detection_rows

        rep.heading("Pooled detection")
        rep.table(["category", "size mm", "n", "detected", "recall"], detection_rows(det),
                  caption=f"false-positive fillets {doc['false_positive_fillets']:.3f} over "
                          f"{doc['clean_fillets']} clean fillets")
    return rep.write(overwrite=True)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)
