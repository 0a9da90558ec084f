"""The sorter's throughput with the results database (``walnut sort --db``) against without.

Run:  python benchmarks/bench_records.py [--seconds 3] [--repeats 3] [--model M.skops] [--db URL] [--thread]

On the default simulated line (200 fragments/s, 1 m/s), in the same process, runs
``simulate_sort`` with its audit log (as ``walnut sort`` does) alternately without and with
the records writer of ``walnut sort --db``: a
:class:`~foodvision.records.process.RecordsProcess` (the writer in a child process; ``--thread``:
the :class:`~foodvision.records.observer.RecordsObserver` and its writer thread in the line's
process, as before) (default: a fresh SQLite file per run;
``--db postgresql://...`` for a server, one fresh database per run is not made: rows of
earlier runs stay).  Prints, as medians over the repeats:

* the sorter's throughput (the summary's ``fragments_per_s``: fragments per second of the
  sorter's processing time) with and without the database, and their ratio;
* the line thread's throughput (fragments per wall second of the run minus the simulator's
  rendering time: sorter, accounting and observer calls), and its ratio;
* the median of the per-repeat ratios (the two runs of a repeat are neighbours in time);
* the CPU time of the line's process during a run with and without the database (load-
  independent; with the child process it no longer includes the writer's);
* the writer thread's CPU time during a run, as a share of the process's CPU time and of the
  sorter's processing time (CPU time hardly depends on the machine's load: a bound on what
  the writer can take from the line thread; in the child process it takes none of the line's
  interpreter lock), and the child process's CPU time;
* how long the writer took after the run to finish (off the line's path) and how many
  rows it wrote.

Goal: both ratios >= 0.95.  Wall times on a shared machine are noisy; the runs alternate so
that load changes hit both sides alike.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from _observer_cpu import LineCpu


def _child_cpu(pid: int | None) -> float:
    """CPU seconds (user + system) used so far by process ``pid`` (Linux /proc; 0 for None)."""
    if pid is None:
        return 0.0
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _one(model, seconds: float, seed: int, db: str | None, tmp: Path, k: int, thread: bool = False) -> dict:
    from foodvision.io.audit import AuditLog
    from foodvision.sorter.simulate import simulate_sort

    run = tmp / f"run-{k:03d}"
    run.mkdir()
    obs = None
    with AuditLog(run / "audit.jsonl", fsync=False) as audit:
        if db is not None:
            url = db if "://" in db else str(run / "results.sqlite")
            if thread:
                from foodvision.records.observer import RecordsObserver

                obs = RecordsObserver(url, run / "records-spool.jsonl", lot_id="BENCH", audit=audit, output_dir=run)
            else:           # what walnut sort --db runs
                from foodvision.records.options import records_observer

                obs = records_observer(url, run, lot="BENCH", preload=("foodvision.sorter.decision",))
                obs.audit = audit
        pid = getattr(obs, "pid", None)
        c0, cpu0 = _child_cpu(pid), time.process_time()
        timed = LineCpu(obs) if obs is not None else None
        s = simulate_sort(seconds, seed, model, audit=audit, observers=[timed] if obs else None)
        cpu = time.process_time() - cpu0
        child = _child_cpu(pid) - c0
    out = {"fragments": s["fragments"], "sorter_fps": s["fragments_per_s"], "cpu_s": cpu,
           "line_fps": s["fragments"] / max(s["wall_seconds"] - s["render_seconds"], 1e-9)}
    if obs is not None:
        t0 = time.perf_counter()
        st = obs.close()
        out.update(close_s=time.perf_counter() - t0, written=st["written"], spooled=st["spooled"],
                   child_cpu_s=child, line_obs_cpu=timed.cpu_s / max(s["processing_seconds"], 1e-9),
                   writer_cpu_share=st["writer_cpu_s"] / max(cpu + child, 1e-9),
                   writer_vs_sorter=st["writer_cpu_s"] / max(s["processing_seconds"], 1e-9))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="belt seconds per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs with and without the database")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None, help="trained model (default: the cached default model)")
    ap.add_argument("--db", default="sqlite", help="'sqlite' (a fresh file per run) or a postgresql:// URL")
    ap.add_argument("--thread", action="store_true",
                    help="the writer as a thread of the line's process (before: RecordsObserver) instead of the "
                         "child process walnut sort --db uses")
    a = ap.parse_args()
    from foodvision.walnut.model import WalnutModel

    if a.model:
        model = WalnutModel.load(a.model)
    else:
        from foodvision.sorter.training import default_model

        model, _ = default_model(seed=0, log=lambda m: print(m, file=sys.stderr))
    db = None if a.db == "sqlite" else a.db
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        _one(model, 0.3, a.seed, None, tmp, 0)            # warm-up: compiled kernels, caches
        res: dict[str, list[dict]] = {"without": [], "with": []}
        k = 1
        for r in range(a.repeats):
            order = ("without", "with") if r % 2 == 0 else ("with", "without")
            for mode in order:
                res[mode].append(_one(model, a.seconds, a.seed, (db or "sqlite") if mode == "with" else None, tmp, k,
                                     thread=a.thread))
                k += 1
    med = {m: {key: statistics.median(x[key] for x in v) for key in v[0] if key != "fragments"} for m, v in res.items()}
    # ratios of the two runs of each repeat (neighbours in time: less exposed to load drifts than the medians)
    pair = {key: statistics.median(w[key] / o[key] for w, o in zip(res["with"], res["without"]))
            for key in ("sorter_fps", "line_fps")}
    frag = res["with"][0]["fragments"]
    print(f"default line, {a.seconds:g} s of belt ({frag} fragments) x {a.repeats} repeats, database: "
          f"{'SQLite file' if db is None else 'PostgreSQL'}, writer in "
          f"{'a thread of the line process' if a.thread else 'a child process'}")
    print(f"sorter fragments/s     without {med['without']['sorter_fps']:9.1f}   with {med['with']['sorter_fps']:9.1f}"
          f"   ratio {med['with']['sorter_fps'] / med['without']['sorter_fps']:.3f}  (goal >= 0.95)")
    print(f"line-thread fragments/s without {med['without']['line_fps']:8.1f}   with {med['with']['line_fps']:9.1f}"
          f"   ratio {med['with']['line_fps'] / med['without']['line_fps']:.3f}  (goal >= 0.95)")
    print(f"median of the per-repeat ratios: sorter {pair['sorter_fps']:.3f}, line thread {pair['line_fps']:.3f}")
    print(f"CPU s of the line's process per run: without {med['without']['cpu_s']:.3f}, with "
          f"{med['with']['cpu_s']:.3f} (ratio {med['with']['cpu_s'] / med['without']['cpu_s']:.3f}); "
          f"child process {med['with']['child_cpu_s']:.3f}")
    print(f"line thread's CPU time in the observer's calls: {100 * med['with']['line_obs_cpu']:.2f} % of the "
          "sorter's processing time (load-independent)")
    print(f"writer thread's CPU time: {100 * med['with']['writer_cpu_share']:.2f} % of the processes', "
          f"{100 * med['with']['writer_vs_sorter']:.2f} % of the sorter's processing time "
          "(load-independent: a bound on what it can take from the line)")
    print(f"writer after the run: {med['with']['close_s']:.3f} s to finish; rows written per run "
          f"{[x['written'] for x in res['with']]}, spooled {[x['spooled'] for x in res['with']]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
