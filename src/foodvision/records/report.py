"""The shift / lot report page: what a lot went through, from the results database.

``index.html`` in the output folder (:class:`foodvision.report.HtmlReport`, the inspection
report's style) with:

* the runs of the lot (line, product, times, software, model and calibration hashes, audit
  head, spooled records);
* counts by decision and reason, and the reject rate over time (figure, bins chosen from the
  lot's time span);
* rejects by reason (figure) and the sorter's decision latency (figure; the poultry line
  records none);
* the worst rejects (the strongest scores) as a table and, where the run saved an image
  crop (poultry products), as images.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from foodvision.records.query import iso_ms, query_records

__all__ = ["write_lot_report"]

#: candidate time bins, ms
_BINS_MS = (1_000, 5_000, 10_000, 30_000, 60_000, 300_000, 600_000, 900_000, 1_800_000, 3_600_000, 7_200_000,
            14_400_000, 28_800_000, 86_400_000)


def _bin_ms(span_ms: int, target: int = 40) -> int:
    for b in _BINS_MS:
        if span_ms / b <= target:
            return b
    return _BINS_MS[-1]


def _crop_figure(path: Path, row: Any, title: str):
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    with np.load(path) as z:
        A = np.asarray(z["A"], np.float32)
        R = np.asarray(z["residual"], np.float32) if "residual" in z.files else None
        t0, u0 = int(z["tick0"]), int(z["u0"])
    panels = [(A, "X-ray attenuation -ln(I/I0)", "gray_r", None)]
    if R is not None:
        panels.append((R, "compensated A - f_XL(D)", "magma", (-0.03, 0.15)))
    fig, axs = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), sharey=True, squeeze=False)
    ext = [u0 - 0.5, u0 + A.shape[1] - 0.5, t0 + A.shape[0] - 0.5, t0 - 0.5]
    for ax, (img, ttl, cmap, lim) in zip(axs[0], panels):
        kw = {"vmin": lim[0], "vmax": lim[1]} if lim else {}
        ax.imshow(np.nan_to_num(img), cmap=cmap, extent=ext, aspect="auto", interpolation="nearest", **kw)
        ax.set_title(ttl, fontsize=9)
        ax.set_xlabel("detector pixel u'")
        for d in ((row.detections or {}).get("items") or []):
            if d.get("bbox"):
                a0, a1, b0, b1 = d["bbox"]
                ax.add_patch(Rectangle((b0 - 1.5, a0 - 1.5), b1 - b0 + 3, a1 - a0 + 3, fill=False, ec="cyan", lw=1.2))
    axs[0][0].set_ylabel("encoder tick")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def write_lot_report(engine: Any, lot: str, out: str | os.PathLike, *, n_worst: int = 8,
                     overwrite: bool = False) -> Path:
    """Write the report of lot ``lot`` into the folder ``out``; return the page's path.

    Parameters
    ----------
    engine : sqlalchemy.engine.Engine
        A results database.
    lot : str
        The lot id (``--lot`` of the runs).
    out : path-like
        Output folder (created); an existing ``index.html`` in it is an error unless ``overwrite``.
    n_worst : int
        Worst rejects listed (and drawn, where an image exists).

    Raises
    ------
    LookupError
        No run of this lot in the database.
    FileExistsError
        ``out/index.html`` exists and ``overwrite`` is False.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import sqlalchemy as sa

    from foodvision.records.schema import decisions, runs
    from foodvision.report.html import HtmlReport

    if int(n_worst) < 0:
        raise ValueError(f"n_worst must be >= 0, got {n_worst!r}")
    out = Path(out)
    if (out / "index.html").exists() and not overwrite:
        raise FileExistsError(f"'{out / 'index.html'}' exists: pass --force to replace the report, "
                              "or choose another --out")
    j = decisions.join(runs, decisions.c.run_id == runs.c.run_id)
    with engine.connect() as conn:
        run_rows = conn.execute(sa.select(runs).where(runs.c.lot_id == lot).order_by(runs.c.started_ms)).all()
        if not run_rows:
            known = [r[0] for r in conn.execute(sa.select(runs.c.lot_id).distinct().limit(20))]
            raise LookupError(f"lot: no run of lot {lot!r} in the database (lots there: "
                              f"{', '.join(str(k) for k in known) or 'none'})")
        per_run = dict(conn.execute(sa.select(decisions.c.run_id, sa.func.count()).select_from(j)
                                    .where(runs.c.lot_id == lot).group_by(decisions.c.run_id)).all())
        t0, t1 = conn.execute(sa.select(sa.func.min(decisions.c.t_ms), sa.func.max(decisions.c.t_ms))
                              .select_from(j).where(runs.c.lot_id == lot)).one()
        b = _bin_ms(int((t1 or 0) - (t0 or 0)))
        tb = (decisions.c.t_ms // b).label("bin")
        rej = sa.func.sum(sa.case((decisions.c.decision == "reject", 1), else_=0))
        over_time = conn.execute(sa.select(tb, sa.func.count(), rej).select_from(j).where(runs.c.lot_id == lot)
                                 .group_by(tb).order_by(tb)).all()
        lat = [r[0] for r in conn.execute(sa.select(decisions.c.latency_ms).select_from(j)
                                          .where(runs.c.lot_id == lot, decisions.c.latency_ms.is_not(None)))]
        worst = conn.execute(sa.select(decisions, runs.c.output_dir, runs.c.line).select_from(j)
                             .where(runs.c.lot_id == lot, decisions.c.decision == "reject",
                                    decisions.c.score.is_not(None))
                             .order_by(sa.desc(decisions.c.score), decisions.c.run_id, decisions.c.item_id)
                             .limit(int(n_worst))).all()
    q = query_records(engine, lot=lot)

    rep = HtmlReport(out, f"Production record: lot {lot}")
    rep.paragraph(f"{len(run_rows)} run(s), {q['decisions']} decisions, "
                  f"{q['by_decision'].get('reject', 0)} rejected, from {iso_ms(t0)} to {iso_ms(t1)} (UTC).")
    rep.heading("Runs")
    rep.table(["run", "line", "line id", "product", "start (UTC)", "end (UTC)", "decisions", "spooled", "software",
               "model sha256", "calibration sha256", "audit head"],
              [[r.run_id[:8], r.line, r.line_id or "-", r.product_code or "-", iso_ms(r.started_ms),
                iso_ms(r.ended_ms) or "not ended", per_run.get(r.run_id, 0),
                "-" if r.records_spooled is None else r.records_spooled, r.software_version,
                (r.model_sha256 or "-")[:12], (r.calibration_sha256 or "-")[:12], (r.audit_head or "-")[:16]]
               for r in run_rows])
    if any(r.ended_ms is None for r in run_rows):
        rep.paragraph("A run without an end time either is still running or its last records are in a spool "
                      "(foodvision records sync).", note=True)
    rep.heading("Decisions by reason")
    rep.table(["decision", "reason", "n", "share"],
              [[r["decision"], r["reason"], r["n"], r["n"] / max(q["decisions"], 1)] for r in q["by_reason"]])
    rep.heading("Per line")
    rep.table(["line", "line id", "runs", "decisions", "rejected", "reject rate"],
              [[r["line"], r["line_id"] or "-", r["runs"], r["decisions"], r["rejected"], r["reject_rate"]]
               for r in q["per_line"]])
    rep.heading("Over time")
    if over_time:
        span = (t1 or 0) - (t0 or 0)
        unit, ums = (("s", 1_000) if span < 600_000 else ("min", 60_000) if span < 36_000_000 else ("h", 3_600_000))
        x = np.array([(int(r[0]) * b - (t0 or 0)) / ums for r in over_time])
        n = np.array([int(r[1]) for r in over_time])
        k = np.array([int(r[2] or 0) for r in over_time])
        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax2 = ax.twinx()
        ax2.bar(x, n, width=b / ums, align="edge", alpha=0.2, color="tab:blue", label="decisions")
        ax2.set_ylabel("decisions per bin")
        ax.step(np.append(x, x[-1] + b / ums), 100 * np.append(k, k[-1]) / np.maximum(np.append(n, n[-1]), 1),
                where="post", color="tab:red", label="reject rate")
        ax.set_zorder(ax2.get_zorder() + 1)
        ax.patch.set_visible(False)
        ax.set_xlabel(f"{unit} from {iso_ms(t0)} (bins of {b / 1000:g} s)")
        ax.set_ylabel("reject rate (%)")
        rep.figure(fig, "reject_rate", f"Reject rate over time (red) and decisions per {b / 1000:g} s bin (blue).")
    rejects = [r for r in q["by_reason"] if r["decision"] == "reject"]
    if rejects:
        fig, ax = plt.subplots(figsize=(6, 0.4 * len(rejects) + 1.2))
        ax.barh([r["reason"] for r in rejects][::-1], [r["n"] for r in rejects][::-1], color="tab:red")
        ax.set_xlabel("rejects")
        rep.figure(fig, "reasons", "Rejects by reason.")
    rep.heading("Decision latency")
    if lat:
        a = np.asarray(lat, float)
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.hist(a, bins=50, color="tab:gray")
        p50, p99 = np.percentile(a, [50, 99])
        for p, lab in ((p50, "p50"), (p99, "p99")):
            ax.axvline(p, color="k", ls="--", lw=0.8)
            ax.annotate(f"{lab} {p:.1f} ms", (p, ax.get_ylim()[1] * 0.9), fontsize=8)
        ax.set_xlabel("decision latency (ms)")
        ax.set_ylabel("decisions")
        rep.figure(fig, "latency", f"Decision latency of {a.size} decisions: p50 {p50:.2f} ms, p99 {p99:.2f} ms, "
                                   f"max {a.max():.2f} ms.")
    else:
        rep.paragraph("No decision latency recorded for this lot (the poultry line records none).")
    rep.heading("Worst rejects (strongest scores)")
    rep.table(["run", "line", "item", "encoder tick", "time (UTC)", "reason", "score", "image"],
              [[r.run_id[:8], r.line, r.item_id, r.encoder_tick, iso_ms(r.t_ms), r.reason, r.score, r.crop or "-"]
               for r in worst])
    drawn = 0
    for r in worst:
        if not r.crop or not r.output_dir:
            continue
        p = Path(r.output_dir) / r.crop
        if not p.exists():
            rep.paragraph(f"run {r.run_id[:8]} item {r.item_id}: image {p} is no longer there.")
            continue
        fig = _crop_figure(p, r, f"run {r.run_id[:8]}, product {r.item_id}: {r.reason}, score {r.score:.2f}")
        rep.figure(fig, f"worst_{r.run_id[:8]}_{int(r.item_id):05d}",
                   f"run {r.run_id[:8]}, product {r.item_id}, tick {r.encoder_tick}: {r.reason} (score {r.score:.2f}); "
                   "detections in cyan.")
        drawn += 1
    if worst and not drawn:
        rep.paragraph("No images for these rejects: the walnut sorter records no crops; poultry runs keep "
                      "theirs in their output folder.")
    return rep.write(overwrite=overwrite)
