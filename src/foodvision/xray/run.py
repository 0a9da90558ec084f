"""One call that inspects a recorded fillet pass end to end (used by ``rig inspect``, the demo, the benchmark)."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

from foodvision._progress import Progress
from foodvision.io.atomic import atomic_write_json
from foodvision.io.audit import AuditVerificationError, open_audit_log, verify_audit_log
from foodvision.io.lock import WriterLock
from foodvision.io.observers import ObserverSet
from foodvision.xray.pipeline import Inspector, InspectorConfig
from foodvision.xray.range import RangeMapper, SheetRegistration, load_rig_luts, read_rig_json
from foodvision.xray.rigcheck import check_rig_fits
from foodvision.xray.source import open_fillet_pass

__all__ = ["inspect_recording", "belt_pixel_mm", "worst_cases", "TICK_RATE_NOTE"]

logger = logging.getLogger(__name__)


def _finite(obj: Any) -> Any:
    """Replace NaN / inf floats by None, recursively (strict JSON)."""
    if isinstance(obj, float):
        return obj if obj == obj and abs(obj) != float("inf") else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj

TICK_RATE_NOTE = "realtime_factor = (n_ticks * pitch / belt_speed) / wall seconds of the inspection loop"


def _tick_offset_sd(rig: dict) -> float | None:
    """Largest standard deviation (ticks) of the sheet's tick offset over the belt region, from the
    calibration's plane standard errors (RIG.json ``coplanarity``: ``offset_mm_std``, ``tilt_x_std``,
    ``tilt_y_std``, taken as independent); None when the rig file has none (e.g. truth.json)."""
    cp = rig.get("coplanarity") or {}
    try:
        so, sx, sy = (float(cp[k]) for k in ("offset_mm_std", "tilt_x_std", "tilt_y_std"))
    except (KeyError, TypeError, ValueError):
        return None
    x = max(abs(float(v)) for v in rig.get("belt_x_range", [-150.0, 150.0]))
    y = float(rig.get("belt_height_range", 60.0))
    pitch = float(rig.get("pitch_mm", 0.4))
    return round(((so ** 2 + (x * sy) ** 2 + (y * sx) ** 2) ** 0.5) / pitch, 4)


def belt_pixel_mm(xray: dict) -> float:
    """Detector pixel projected to the belt (mm): source height over |f'| (source-detector distance in pixels)."""
    from foodvision.camera import LineScanCamera

    cam = LineScanCamera.from_dict(xray)
    return float(abs(cam.source_xy[1]) / abs(cam.f))


def worst_cases(products: list[dict], ev: dict | None, n: int = 6) -> list[tuple[int, str]]:
    """Products to draw, worst first: missed bone >= 2 mm, false-positive fillets, other misses, strongest rejects."""
    ranked: list[tuple[int, int, str]] = []
    order = {"bone": 0, "metal": 1, "glass": 2, "stone": 3, "plastic": 4}

    def product_at(tick):
        return next((p for p in products if p["ticks"][0] <= tick <= p["ticks"][1]), None)

    if ev:
        for m in ev.get("missed", []):
            p = product_at(m["tick"])
            if p is None:
                continue
            big_bone = m["category"] == "bone" and m["size_mm"] >= 2.0
            ranked.append((0 if big_bone else 2 + order.get(m["category"], 5), p["index"],
                           f"missed {m['category']} {m['size_mm']} mm"))
        cticks = [t for t in ev.get("_contaminant_ticks", [])]
        for p in products:
            if p["decision"] == "reject" and not any(p["ticks"][0] <= t <= p["ticks"][1] for t in cticks):
                ranked.append((1, p["index"], "false positive"))
    for p in sorted((p for p in products if p["detections"]), key=lambda p: -max(d["score"] for d in p["detections"])):
        ranked.append((9, p["index"], "reject"))
    ranked.sort(key=lambda x: x[0])
    seen, uniq = set(), []
    for _, i, why in ranked:
        if i not in seen:
            seen.add(i)
            uniq.append((i, why))
    return uniq[:n]


def _move_stale_crops(crops: Path, written: set[str]) -> dict[str, Any] | None:
    """Move the crops in ``crops`` that this run did not write (an earlier run's, e.g. with more products,
    before ``--force``) into ``crops/../crops-replaced/<UTC time>/``: the folder then holds exactly this run's
    crops, and nothing an earlier audit log refers to is deleted.  Returns ``{"n", "to"}`` or None."""
    if not crops.is_dir():
        return None
    stale = sorted(f for f in crops.iterdir() if f.is_file() and f.name not in written and not f.name.startswith("."))
    if not stale:
        return None
    dest = crops.parent / "crops-replaced" / time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    k = 1
    while dest.exists():
        dest = dest.with_name(dest.name.split("~")[0] + f"~{k}")
        k += 1
    dest.mkdir(parents=True)
    for f in stale:
        os.replace(f, dest / f.name)
    logger.warning("moved %d crops of an earlier run (not written by this one) to %s", len(stale), dest)
    return {"n": len(stale), "to": str(dest)}


def inspect_recording(recording, rig_json, out=None, *, config: InspectorConfig | None = None,
                      belt_speed_m_s: float = 0.42, segment: str | None = None, force: bool = False,
                      progress: Progress | None = None, report: bool = True, block: int = 256,
                      sheet_delay: bool = True, observers: Any = None, source: Any = None,
                      rig_check: bool = True, key: Any = "default", workers: int = 2) -> dict[str, Any]:
    """Inspect the fillet pass of ``recording`` with the calibrated rig ``rig_json``.

    Parameters
    ----------
    recording : path-like
        Recording folder with a ``"profiles"`` segment.
    rig_json : path-like or dict
        ``RIG.json`` from ``rig calibrate`` (or ``truth.json``, same schema).
    out : path-like, optional
        Output folder (audit log, crops, ``inspection.json``, report); default
        ``<recording>-inspection``.  An existing folder holding results is an
        error unless ``force``.  Every input is read and checked before the
        folder is touched; one inspection writes a folder at a time
        (``inspection.json.lock``, naming its holder); its ``audit.jsonl`` is
        never deleted: a rerun (after a killed run, or with ``force``) appends
        a new signed run to it, so every earlier record is kept (a broken log
        is moved aside under ``force``).
    key : "default", path-like or None
        Signing key of the audit log (:class:`foodvision.io.audit.AuditLog`).
    config : InspectorConfig, optional
    belt_speed_m_s : float
        Line speed for the real-time factor (0.42 m/s = 25 m/min).
    progress : callable(done, total), optional
        Called after each block with the ticks inspected and the ticks of the pass (the protocol of
        :mod:`foodvision._progress`).
    sheet_delay : bool
        Register the range with the X-ray lines through the laser sheet's tick
        offsets when the rig's sheet is off the beam plane (default; see
        :class:`foodvision.xray.range.SheetRegistration`).  False: frame k with
        line k (the coplanar assumption), for comparison.
    rig_check : bool
        Before anything is written, check that the rig file fits the recording (cameras,
        sensors, stripe rows on empty belt: :func:`foodvision.xray.rigcheck.check_rig_fits`)
        and raise :class:`~foodvision.xray.rigcheck.RigMismatchError` if not (default).
        False skips it (``rig inspect --no-rig-check``); the summary's ``rig_check`` says which.
    observers : iterable of LineObserver, optional
        Told of the run's start, every finished product (its decision and, for a
        reject, a reject command), the running counts, and the final summary
        (:mod:`foodvision.io.observers`); a failing observer never stops the line.
    workers : int
        Threads inspecting finished products while the loop maps and segments the next ticks
        (:class:`~foodvision.xray.pipeline.Inspector`; 0: one thread does everything).  The
        decisions do not depend on it.

    source : block source, optional
        Inspect this instead of the recording's fillet pass: anything with ``blocks(block)``,
        ``xray_references()``, ``n_ticks`` and ``rig`` (e.g. the rig's cameras,
        :class:`foodvision.acquire.rig.RigCameraSource`); ``recording`` then names the run
        (default output folder, the simulator's truth if it has one).

    Returns
    -------
    dict
        The ``rig inspect --json`` document (see ``docs/inspection.md``).

    Raises
    ------
    foodvision.io.lock.LockedError
        Another inspection writes the folder.
    foodvision.io.audit.AuditVerificationError
        The audit log does not verify after the run (the results are written, with ``audit.ok`` false).
    """

    rec = Path(recording)
    if not rec.name:  # '.', '..', '/': the default output folder is named after the resolved folder
        rec = rec.resolve()
    seg = open_fillet_pass(rec, segment) if source is None else source
    # read once, and before the output folder is touched (a bad rig file deletes no old audit log):
    # the LUTs and the belt geometry below come from this dict
    rig = read_rig_json(rig_json)
    # devices (the emulated rig cameras) serve the recording's pass: the check reads it from the recording
    checked = seg if source is None else open_fillet_pass(rec, segment)
    fit = check_rig_fits(checked, rig) if rig_check else {"ok": None, "note": "skipped (--no-rig-check)"}
    luts, info = load_rig_luts(rig, sheet_delay=sheet_delay)
    mapper = RangeMapper(luts, info["n_pixels"], tick_offsets=info["tick_offsets"])
    lo, hi = mapper.tick_offset_range
    reg = SheetRegistration(mapper) if mapper.tick_offsets else None
    delay = {"applied": reg is not None, "tick_offset_range": [round(lo, 4), round(hi, 4)],
             "lead_ticks": reg.lead if reg else 0, "back_ticks": reg.back if reg else 0,
             "tick_offset_sd_max": _tick_offset_sd(rig) if reg else None}
    pitch = float(seg.rig.get("pitch_mm", rig.get("pitch_mm", 0.4)))
    pix = belt_pixel_mm(rig["xray"])
    dark, bright = seg.xray_references()
    cfg = config or InspectorConfig(save_crops="all")
    from foodvision.io.signing import resolve_key

    key, _ = resolve_key(key)          # a bad key file is an input error too
    # every input is read: now the output folder (locked, results refused without force, log continued)
    out = Path(out) if out is not None else rec.with_name(rec.name + "-inspection")
    result_file = out / "inspection.json"
    if result_file.exists() and not force:
        raise FileExistsError(f"'{result_file}' exists: pass --force to replace the results, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    with WriterLock(result_file, "inspection folder"):
        if result_file.exists() and not force:   # finished by another inspection while we started
            raise FileExistsError(f"'{result_file}' exists: pass --force to replace the results, or choose "
                                  "another --out")
        return _inspect(rec, seg, rig, luts, info, mapper, reg, delay, pitch, pix, dark, bright, cfg, out,
                        result_file, force, progress, report, block, belt_speed_m_s, observers, key, fit, workers)


def _inspect(rec, seg, rig, luts, info, mapper, reg, delay, pitch, pix, dark, bright, cfg, out, result_file, force,
             progress, report, block, belt_speed_m_s, observers, key, fit, workers) -> dict[str, Any]:
    from foodvision.xray.evaluate import evaluate, load_truth

    audit_path = out / "audit.jsonl"
    products = []
    obs = ObserverSet(observers)
    obs.run_start({"line": "poultry", "recording": str(rec), "n_ticks": seg.n_ticks, "pitch_mm": pitch,
                   "belt_speed_m_s": belt_speed_m_s, "rig_sha256": rig.get("sha256"),
                   "crops_dir": str(out / "crops")})
    logger.info("inspecting %s (%d ticks, sheet delay %s) into %s", rec, seg.n_ticks,
                "applied" if reg is not None else "not applied", out)
    with open_audit_log(audit_path, existing="append", force=force, fsync=False, key=key,
                        run_info={"command": "rig inspect", "recording": str(rec), "rig_sha256": rig.get("sha256"),
                                  "n_ticks": seg.n_ticks}) as audit:
        insp = Inspector(mapper, dark, bright, pitch_mm=pitch, pixel_mm=pix, config=cfg, audit=audit,
                         crops_dir=out / "crops", workers=workers)
        t0 = time.perf_counter()
        c0 = time.thread_time()
        for r in insp.run(seg, progress=progress, block=block):
            products.append(r.to_dict())
            if obs:
                p = products[-1]
                obs.decisions([p])
                if p["decision"] == "reject":
                    obs.commands([{"product": p["index"], "ticks": p["ticks"], "reasons": p["reasons"]}])
                obs.status({"state": "running", "products": len(products),
                            "rejected": sum(q["decision"] == "reject" for q in products),
                            "tick": int(p["ticks"][1]), "n_ticks": seg.n_ticks})
        wall = time.perf_counter() - t0
        loop_cpu = time.thread_time() - c0
    summary_stale = _move_stale_crops(out / "crops", {p["crop"] for p in products if p.get("crop")})
    run_records = audit.run_records
    check = verify_audit_log(audit_path)
    logger.info("%d products, %d rejected, in %.1f s; audit log ok: %s", len(products),
                sum(p["decision"] == "reject" for p in products), wall, check.ok)
    line_seconds = seg.n_ticks * pitch / 1000.0 / belt_speed_m_s
    rt = line_seconds / wall if wall > 0 else float("inf")
    summary: dict[str, Any] = {"fillets": None, "products": len(products), "false_positive_fillets": None,
                               "realtime_factor": round(rt, 3), "belt_speed_m_s": belt_speed_m_s,
                               "max_belt_speed_m_s": round(rt * belt_speed_m_s, 3), "n_ticks": seg.n_ticks,
                               "pitch_mm": pitch, "wall_seconds": round(wall, 3), "baseline": cfg.baseline,
                               "workers": workers,
                               "cpu_seconds": {"calling_thread": round(loop_cpu, 3),
                                               "workers": round(insp.cpu_seconds["workers"], 3),
                                               "reader": round(insp.cpu_seconds["reader"], 3)},
                               "rejected": sum(p["decision"] == "reject" for p in products),
                               "bad_ticks": len(insp.bad_ticks),
                               "f_xl": {"coef": [float(c) for c in insp.mapping.coef_],
                                        "coef_std": [float(c) for c in insp.mapping.coef_std_],
                                        "scale": insp.mapping.scale_} if insp.mapping is not None else None,
                               "psf_sigma_px": insp.psf_sigma_px, "lut_cameras": info.get("ccd_source"),
                               "laser_sheet": info.get("laser_sheet"), "sheet_delay": delay,
                               "audit": {"path": str(audit_path), **check.to_dict(), "run_records": run_records,
                                         "previous_run": audit.previous_run,
                                         "moved_aside": str(audit.moved_aside) if audit.moved_aside else None},
                               "output": str(out), "rig_check": fit, "stale_crops_moved": summary_stale}
    truth = None
    try:
        truth = load_truth(rec)
    except FileNotFoundError:
        pass
    ev = evb = None
    if truth is not None:
        ev = evaluate(truth, products)
        summary.update(detection=ev["detection"], fillets=ev["fillets"], clean_fillets=ev["clean_fillets"],
                       false_positive_fillets=ev["false_positive_fillets"],
                       contaminated_fillets_rejected=ev["contaminated_fillets_rejected"], missed=ev["missed"],
                       baseline_uncompensated={"detection": None, "false_positive_fillets": None,
                                               "contaminated_fillets_rejected": None})
        if cfg.baseline:
            evb = evaluate(truth, products, key="baseline_detections", decision_key="baseline_decision")
            summary["baseline_uncompensated"] = {"detection": evb["detection"],
                                                 "false_positive_fillets": evb["false_positive_fillets"],
                                                 "contaminated_fillets_rejected": evb["contaminated_fillets_rejected"]}
    else:
        summary.update(detection=None, baseline_uncompensated={"detection": None, "false_positive_fillets": None},
                       note="no fillets_truth.json beside the recording: decisions only, no recall")
    products = _finite(products)
    atomic_write_json(out / "products.json", products, overwrite=True)
    if report and truth is not None:
        from foodvision.xray.report import write_report

        if ev is not None:
            ev["_contaminant_ticks"] = [c["tick"] for f in truth["fillets"] for c in f["contaminants"]]
        cases = worst_cases(products, ev)
        summary["report"] = str(write_report(out / "report", summary, products, out / "crops", truth, cases))
    summary = _finite(summary)
    atomic_write_json(result_file, summary, overwrite=True)
    obs.run_end(summary)
    if not check.ok:
        raise AuditVerificationError(f"the audit log {audit_path} does not verify after the run: line "
                                     f"{check.first_bad_line}: {check.reason} (results written to {out}, marked "
                                     "audit.ok false)")
    return summary
