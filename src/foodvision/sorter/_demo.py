"""``foodvision demo`` section: a few seconds of the simulated belt through the sorter."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["run"]


def run(console: Any, out: Path, seed: int, quick: bool) -> dict:
    """Sort ``2`` (quick) or ``10`` seconds of belt; print the accounting table; write the audit log.

    Returns the JSON summary of :func:`foodvision.sorter.simulate.simulate_sort`
    (without the line's full configuration) plus the audit check.
    """
    from foodvision.io.atomic import atomic_write_json
    from foodvision.io.audit import AuditLog, verify_audit_log
    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.dashboard import accounting_table
    from foodvision.sorter.simulate import simulate_sort
    from foodvision.sorter.training import default_model

    out = Path(out)
    model, mpath = default_model(seed=0, log=lambda m: console.print(m))
    console.print(f"model {mpath.name}: features {', '.join(model.feature_names)} "
                  f"(out-of-fold accuracy {model.metadata.get('oof_accuracy', float('nan')):.3f})")
    seconds = 2.0 if quick else 10.0
    audit = out / "audit.jsonl"
    with AuditLog(audit, fsync="background") as log:
        summary = simulate_sort(seconds, seed, model, line_config=LineConfig(), audit=log)
    check = verify_audit_log(audit)
    summary.pop("line", None)
    summary["audit_log"] = str(audit)
    summary["audit_ok"] = check.ok
    summary["audit_records"] = check.n_records
    console.print(accounting_table(summary, title=f"Sorter: {seconds:g} s of belt at 200 fragments/s"))
    console.print(f"audit log {audit}: {'chain OK' if check.ok else 'BROKEN'} ({check.n_records} records)")
    atomic_write_json(out / "summary.json", summary)
    keys = ("fragments", "fragments_per_s", "realtime_factor", "shells", "shell_escapes", "meats", "meat_lost",
            "latency_ms_p99", "decisions_logged", "mistimed_rejects", "shell_pieces_per_ton_meat", "audit_ok",
            "belt_seconds", "processing_seconds", "render_seconds", "model_sha256")
    return {k: summary.get(k) for k in keys}
