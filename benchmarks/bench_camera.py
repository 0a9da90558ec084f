"""Benchmark: the walnut twin through the camera stack (pylon's emulated GenICam camera).

    python benchmarks/bench_camera.py [--seconds 4] [--seed 0] [--repeats 3] [--acquisition process|thread] [--json]

The simulated conveyor's blocks are pre-rendered into the emulated camera's image feed
(rendering is off the critical path), then the sorter runs on them twice in the same
process, interleaved ``--repeats`` times:

* through the camera stack: software frame triggers, pylon grabs with block ids, encoder
  counts from the frame counter, a background acquisition thread;
* from a recording of the same frames (the feed's TIFF files read directly).

With ``--acquisition process`` (the default) the camera is opened and grabbed by a child
process that hands the frames over through a shared-memory ring
(:class:`foodvision.acquire.process.ProcessCamera`); ``thread`` grabs in a thread of the
sorter's process.

Printed (and with ``--json`` as keys): ``decisions_equal`` (every audit record but its
latency is the same both ways), ``gap_failed_safe`` (a frame lost at the transport is
detected as a block-id gap and its belt region rejected), ``throughput_ratio`` (fragments
per wall second through the camera over from the recording; goal >= 0.9),
``latency_ms_p50`` / ``latency_ms_p99`` (the sorter's latency from a block's last line to
the decision, through the camera) at the default walnut line (1 m/s, 200 fragments/s);
``parent_cpu_s_camera`` / ``parent_cpu_s_recording`` (CPU time of the sorter's process
during the sort, s), ``parent_cpu_ratio`` (recording over camera: 1 means the camera costs
the sorter's process nothing) and ``child_cpu_s`` (the acquisition process's CPU time).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("PYLON_CAMEMU", "1")


def _records(path: Path) -> list[dict]:
    """The run's data records without their latencies (:func:`foodvision.io.audit.data_records`)."""
    from foodvision.io.audit import data_records

    return [{k: v for k, v in r.items() if k != "latency_ms"} for r in data_records(path)]


def run(model, seconds: float, seed: int, via: str, folder: Path, lose=(), acquisition: str = "process"
        ) -> tuple[dict, Path]:
    from foodvision.io.audit import AuditLog
    from foodvision.sim.camera_feed import CameraFedLine
    from foodvision.sim.walnut_line import LineConfig, SimulatedLine
    from foodvision.sorter.simulate import simulate_sort

    log = folder / f"audit-{via}-{len(list(folder.glob('audit-*')))}.jsonl"
    with AuditLog(log, fsync=False) as audit:
        with CameraFedLine(SimulatedLine(LineConfig(), seed=seed), seconds, "pylon://emulator", via=via,
                           lose_frames=lose, acquisition=acquisition) as line:
            c0 = time.process_time()
            s = simulate_sort(seconds, seed, model, audit=audit, line=line)
            s["parent_cpu_s"] = time.process_time() - c0
            s["camera"] = line.describe()["camera"]
    return s, log


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--acquisition", choices=("process", "thread"), default="process",
                    help="grab in a child process (shared-memory ring) or in a thread of this process")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from threadpoolctl import threadpool_limits

    from foodvision.sorter.training import default_model

    model, _ = default_model(seed=0)
    tmp = Path(tempfile.mkdtemp(prefix="bench-camera-"))
    rates = {"camera": [], "files": []}
    cpu = {"camera": [], "files": []}
    child_cpu = []
    late = 0          # decisions made after their valve's open tick (wall-clock lateness on a loaded machine)
    lat50, lat99 = [], []
    equal = True
    with threadpool_limits(1):
        for _ in range(args.repeats):
            ref = None
            for via in ("files", "camera"):
                s, log = run(model, args.seconds, args.seed, via, tmp, acquisition=args.acquisition)
                rates[via].append(s["fragments"] / s["wall_seconds"])
                cpu[via].append(s["parent_cpu_s"])
                late += s["late_decisions"]
                if via == "camera":
                    lat50.append(s["latency_ms_p50"])
                    lat99.append(s["latency_ms_p99"])
                    child_cpu.append(s["camera"].get("child_cpu_s", 0.0))
                    equal &= _records(log) == ref
                else:
                    ref = _records(log)
        lost = 10
        s, log = run(model, min(args.seconds, 1.0), args.seed, "camera", tmp, lose={lost},
                     acquisition=args.acquisition)
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    lines = 128
    gap = (lost * lines, (lost + 1) * lines - 1)
    gap_ok = (s["camera"]["gaps"] == 1 and any(r.get("type") == "region_reject" and r["reason"].startswith("tick_gap")
                                               and r["tick0"] <= gap[0] and r["tick1"] >= gap[1] for r in recs))
    doc = {"decisions_equal": bool(equal), "gap_failed_safe": bool(gap_ok),
           "throughput_ratio": statistics.median(rates["camera"]) / statistics.median(rates["files"]),
           "fragments_per_s_camera": statistics.median(rates["camera"]),
           "fragments_per_s_recording": statistics.median(rates["files"]),
           "latency_ms_p50": statistics.median(lat50), "latency_ms_p99": statistics.median(lat99),
           "parent_cpu_s_camera": statistics.median(cpu["camera"]),
           "parent_cpu_s_recording": statistics.median(cpu["files"]),
           "parent_cpu_ratio": statistics.median(cpu["files"]) / statistics.median(cpu["camera"]),
           "child_cpu_s": statistics.median(child_cpu), "acquisition": args.acquisition,
           "late_decisions": late,
           "seconds": args.seconds, "repeats": args.repeats}
    if args.json:
        print(json.dumps(doc))
    else:
        for k, v in doc.items():
            print(f"{k:28s} {v:.3f}" if isinstance(v, float) else f"{k:28s} {v}")


if __name__ == "__main__":
    main()
