"""Soak: the walnut sorter and the poultry inspector over hours of simulated line, memory and files sampled.

Run:  python benchmarks/bench_soak.py [--line-hours 1.0] [--sample-seconds 5] [--seed 0] [--model M.skops]
                                      [--out DIR] [--json]

Each stage runs as fast as it goes (no real-time pacing) for ``--line-hours`` of line:

1. the sorter on the simulated walnut line (200 fragments/s, 1 m/s), one continuous run with its
   signed audit log (fsync from the background thread, as ``walnut sort`` does);
2. the X-ray inspector on a recorded fillet pass of the default rig (three fillets, two contaminated),
   inspected pass after pass by fresh inspectors writing one signed audit log (each pass is a run)
   until the recorded line time adds up to ``--line-hours`` (at 0.42 m/s).

Every ``--sample-seconds`` of wall time it samples the process's resident memory and its open file
descriptors (psutil if installed, else /proc/self); it reports, per stage, the least-squares slope of
RSS in MB per hour of line over the samples after the first 10 % of line (goal: flat, i.e. near 0
and within the sampling noise), the open-files slope and range, and whether the stage's audit log
verifies (``foodvision audit verify``'s check, strict: complete runs, signatures).  With ``--json``
prints one JSON object.  Wall-time figures on a shared machine are noisy; the slopes are per hour of
line, not of wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _rss_mb_and_fds() -> tuple[float, int]:
    try:
        import psutil

        p = psutil.Process()
        return p.memory_info().rss / 2**20, p.num_fds()
    except ImportError:
        with open("/proc/self/status") as fh:
            rss = next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:")) / 1024
        return rss, len(os.listdir("/proc/self/fd"))


class Sampler:
    """Samples (line hours, wall s, RSS MB, open fds) at most every ``period`` wall seconds."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.samples: list[tuple[float, float, float, int]] = []
        self._t0 = time.perf_counter()
        self._last = -1e9

    def __call__(self, line_hours: float, force: bool = False) -> None:
        now = time.perf_counter()
        if force or now - self._last >= self.period:
            self._last = now
            rss, fds = _rss_mb_and_fds()
            self.samples.append((line_hours, now - self._t0, rss, fds))

    def report(self) -> dict:
        s = np.array(self.samples, float)
        if len(s) < 3:
            return {"samples": len(s), "rss_slope_mb_per_line_hour": None, "note": "too few samples"}
        keep = s[s[:, 0] >= 0.1 * s[-1, 0]]
        keep = keep if len(keep) >= 3 else s
        slope_rss = float(np.polyfit(keep[:, 0], keep[:, 2], 1)[0])
        slope_fds = float(np.polyfit(keep[:, 0], keep[:, 3], 1)[0])
        return {"samples": len(s), "line_hours": round(float(s[-1, 0]), 4), "wall_seconds": round(float(s[-1, 1]), 1),
                "rss_mb_first": round(float(s[0, 2]), 1), "rss_mb_last": round(float(s[-1, 2]), 1),
                "rss_mb_max": round(float(s[:, 2].max()), 1),
                "rss_slope_mb_per_line_hour": round(slope_rss, 2),
                "rss_mb_spread_after_warmup": round(float(keep[:, 2].max() - keep[:, 2].min()), 1),
                "open_files_min": int(s[:, 3].min()), "open_files_max": int(s[:, 3].max()),
                "open_files_slope_per_line_hour": round(slope_fds, 2)}


def soak_sorter(line_hours: float, seed: int, model_path: str | None, out: Path, period: float) -> dict:
    from foodvision.io.audit import AuditLog, verify_audit_log
    from foodvision.sorter.simulate import simulate_sort
    from foodvision.sorter.training import default_model
    from foodvision.walnut.model import WalnutModel

    model = WalnutModel.load(model_path, require_signature=True) if model_path else default_model(seed=0)[0]
    seconds = line_hours * 3600.0
    sampler = Sampler(period)
    log_path = out / "sorter-audit.jsonl"
    sampler(0.0, force=True)
    with AuditLog(log_path, fsync="background", run_info={"command": "bench_soak sorter"}) as log:
        summary = simulate_sort(seconds, seed, model, audit=log,
                                progress=lambda done, total: sampler(line_hours * done / max(total, 1)))
    sampler(line_hours, force=True)
    check = verify_audit_log(log_path)
    return {"stage": "sorter", **sampler.report(), "fragments": summary["fragments"],
            "realtime_factor": summary.get("realtime_factor"), "audit_ok": check.ok, "audit_records": check.n_records,
            "audit_reason": check.reason, "audit_log": str(log_path)}


def _fillet_recording(folder: Path, seed: int) -> Path:
    from threadpoolctl import threadpool_limits

    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.rig import default_rig
    from foodvision.sim.twin import RigTwin

    rec = folder / "REC"
    if (rec / "manifest.json").exists():
        return rec
    rig = default_rig()
    twin = RigTwin(rig, seed=3 + seed)
    w = RecordingWriter(rec, rig.public(), None, overwrite=True)
    with threadpool_limits(1):
        simulate_fillets(w, twin, 3, np.random.default_rng(5 + seed), layout_kwargs={"contaminated_fraction": 0.67})
    w.write_json("truth.json", twin.truth())
    w.close()
    return rec


def soak_inspector(line_hours: float, seed: int, out: Path, period: float, belt_speed: float = 0.42) -> dict:
    from threadpoolctl import threadpool_limits

    from foodvision.io.audit import AuditLog, verify_audit_log
    from foodvision.xray.pipeline import Inspector, InspectorConfig
    from foodvision.xray.range import RangeMapper, load_rig_luts, read_rig_json
    from foodvision.xray.run import belt_pixel_mm
    from foodvision.xray.source import open_fillet_pass

    rec = _fillet_recording(out, seed)
    rig = read_rig_json(rec / "truth.json")
    luts, info = load_rig_luts(rig)
    mapper = RangeMapper(luts, info["n_pixels"], tick_offsets=info["tick_offsets"])
    pix = belt_pixel_mm(rig["xray"])
    sampler = Sampler(period)
    log_path = out / "inspector-audit.jsonl"
    done_h, passes, products, rejected = 0.0, 0, 0, 0
    sampler(0.0, force=True)
    with threadpool_limits(1), AuditLog(log_path, fsync=False, run_info={"command": "bench_soak inspector"}) as log:
        while done_h < line_hours:
            seg = open_fillet_pass(rec)
            pitch = float(seg.rig.get("pitch_mm", rig.get("pitch_mm", 0.4)))
            pass_h = seg.n_ticks * pitch / 1000.0 / belt_speed / 3600.0
            dark, bright = seg.xray_references()
            insp = Inspector(mapper, dark, bright, pitch_mm=pitch, pixel_mm=pix, config=InspectorConfig(), audit=log,
                             crops_dir=None)
            base = done_h
            for r in insp.run(seg, progress=lambda d, t, base=base, ph=pass_h: sampler(base + ph * d / max(t or 1, 1))):
                products += 1
                rejected += r.decision == "reject"
            done_h += pass_h
            passes += 1
            sampler(done_h)
    sampler(done_h, force=True)
    check = verify_audit_log(log_path)
    return {"stage": "inspector", **sampler.report(), "passes": passes, "products": products, "rejected": rejected,
            "audit_ok": check.ok, "audit_records": check.n_records, "audit_reason": check.reason,
            "audit_log": str(log_path)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--line-hours", type=float, default=1.0, help="Hours of line per stage (default 1.0).")
    ap.add_argument("--sample-seconds", type=float, default=5.0, help="Wall seconds between samples (default 5).")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None, help="Signed sorter model (default: the cached default model).")
    ap.add_argument("--out", default=None, help="Folder of the audit logs and the recording (default: temporary).")
    ap.add_argument("--stages", default="sorter,inspector", help="Comma-separated: sorter, inspector.")
    ap.add_argument("--json", action="store_true", help="Print one JSON object.")
    a = ap.parse_args(argv)
    if not (np.isfinite(a.line_hours) and a.line_hours > 0):
        ap.error(f"--line-hours must be a positive number of hours, got {a.line_hours}")
    if not (np.isfinite(a.sample_seconds) and a.sample_seconds > 0):
        ap.error(f"--sample-seconds must be positive, got {a.sample_seconds}")
    stages = [s.strip() for s in a.stages.split(",") if s.strip()]
    if not stages or set(stages) - {"sorter", "inspector"}:
        ap.error(f"--stages must name sorter and/or inspector, got {a.stages!r}")
    with tempfile.TemporaryDirectory(prefix="fv-soak-") as td:
        out = Path(a.out) if a.out else Path(td)
        out.mkdir(parents=True, exist_ok=True)
        for name in ("sorter-audit.jsonl", "inspector-audit.jsonl"):
            if (out / name).exists():
                ap.error(f"'{out / name}' exists: choose another --out (an audit log is never overwritten)")
        res = {"line_hours": a.line_hours, "sample_seconds": a.sample_seconds, "seed": a.seed,
               "machine": {"cpus": os.cpu_count(), "load_1min": round(os.getloadavg()[0], 2)}, "stages": []}
        if "sorter" in stages:
            res["stages"].append(soak_sorter(a.line_hours, a.seed, a.model, out, a.sample_seconds))
        if "inspector" in stages:
            res["stages"].append(soak_inspector(a.line_hours, a.seed, out, a.sample_seconds))
    res["audit_logs_verify"] = all(s["audit_ok"] for s in res["stages"])
    if a.json:
        print(json.dumps(res))
    else:
        for s in res["stages"]:
            print(f"{s['stage']}: {s.get('line_hours')} h of line in {s.get('wall_seconds')} s wall, "
                  f"{s['samples']} samples; RSS {s.get('rss_mb_first')} -> {s.get('rss_mb_last')} MB "
                  f"(max {s.get('rss_mb_max')}), slope {s.get('rss_slope_mb_per_line_hour')} MB per line hour "
                  f"after warm-up (spread {s.get('rss_mb_spread_after_warmup')} MB); open files "
                  f"{s.get('open_files_min')}..{s.get('open_files_max')}; audit log "
                  f"{'verifies' if s['audit_ok'] else 'BROKEN: ' + s['audit_reason']} ({s['audit_records']} records)")
    return 0 if res["audit_logs_verify"] else 1


if __name__ == "__main__":
    sys.exit(main())
