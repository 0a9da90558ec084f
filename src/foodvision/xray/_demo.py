"""``foodvision demo`` section: a short inspection run on the simulated poultry line and its table."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def run(console, out: Path, seed: int, quick: bool) -> dict:
    """Simulate a few fillets (twin, true calibration), inspect them, print the detection table."""
    from rich.table import Table
    from threadpoolctl import threadpool_limits

    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.rig import default_rig
    from foodvision.sim.twin import RigTwin
    from foodvision.xray.report import detection_rows
    from foodvision.xray.run import inspect_recording

    n = 4 if quick else 40
    rig = default_rig()
    twin = RigTwin(rig, seed=seed)
    rec = Path(out) / "fillets-rec"
    with threadpool_limits(1):
        w = RecordingWriter(rec, rig.public(), None)
        try:
            sim = simulate_fillets(w, twin, n, np.random.default_rng(seed))
            w.write_json("truth.json", twin.truth())
            w.close()
        except BaseException:
            w.abort()
            raise
        console.print(f"simulated {n} fillets ({sim['n_ticks']} ticks) in {sim['seconds']} s; "
                      f"contaminants {sim['n_contaminants']}")
        # the rig's true calibration stands in for RIG.json here (same schema); the rig section calibrates
        s = inspect_recording(rec, rec / "truth.json", Path(out) / "result")
    t = Table(title="contaminant detection (compensated | baseline)")
    for h in ("category", "size mm", "n", "detected", "baseline detected"):
        t.add_column(h, justify="right")
    base = detection_rows(s["baseline_uncompensated"]["detection"])
    for r, b in zip(detection_rows(s["detection"]), base):
        if r[2]:
            t.add_row(r[0], r[1], str(r[2]), str(r[3]), str(b[3]))
    console.print(t)
    console.print(f"false-positive fillets {s['false_positive_fillets']:.3f} (baseline "
                  f"{s['baseline_uncompensated']['false_positive_fillets']:.3f}); realtime factor "
                  f"{s['realtime_factor']} at {s['belt_speed_m_s']} m/s; report {s.get('report')}")
    return {k: s[k] for k in ("fillets", "false_positive_fillets", "realtime_factor", "belt_speed_m_s")} | {
        "bone_recall_ge_2mm": s["detection"]["bone"]["recall_ge_2mm"],
        "baseline_false_positive_fillets": s["baseline_uncompensated"]["false_positive_fillets"]}
