"""Cold start of the main CLI commands: first run with an empty numba cache against a warm run.

Run:  python benchmarks/bench_coldstart.py [--only walnut-sort rig-simulate rig-calibrate demo] [--kernels 15]

For each command, in the same run: a **cold** run with ``NUMBA_CACHE_DIR``
pointed at a new empty folder (what a fresh install or clone sees), then a
**warm** run with the cache the cold run left, each in its own process.
Prints wall and CPU seconds (the child's user + system time) of both and the
ratio cold / warm (goal: <= 2), and, from the cold run, the numba compile
time per kernel (every ``Dispatcher.compile`` timed in the child; nested
compiles count in their caller too), the top ``--kernels``.

The commands (their outputs go to a temporary folder):

* ``walnut sort --simulate --seconds 2 --json`` (the default model must be
  cached: it is trained once if not, before the measurement);
* ``rig simulate --fillets 2``;
* ``rig calibrate`` (on the recording of ``rig simulate --fillets 0``, made
  once before);
* ``demo``.

Wall times on a loaded machine are inflated; CPU time is less so, and the
ratio of two runs taken back to back is what counts.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_CHILD = "--child"


def _child(report: str, argv: list[str]) -> int:
    """Run the CLI in this process with every numba compile timed into ``report`` (JSON)."""
    import atexit

    from numba.core import dispatcher

    times: dict[str, list[float]] = {}
    orig = dispatcher.Dispatcher.compile

    def timed(self, sig):  # noqa: ANN001 - numba's signature
        t0 = time.perf_counter()
        try:
            return orig(self, sig)
        finally:
            dt = time.perf_counter() - t0
            key = f"{self.py_func.__module__}.{self.py_func.__qualname__}"
            times.setdefault(key, []).append(dt)

    dispatcher.Dispatcher.compile = timed

    def dump() -> None:
        Path(report).write_text(json.dumps(times))

    atexit.register(dump)
    from foodvision.cli import main

    sys.argv = ["foodvision", *argv]
    try:
        main()
    except SystemExit as exc:
        dump()
        return int(exc.code or 0)
    dump()
    return 0


def _run(argv: list[str], cache: Path, work: Path, report: Path | None = None) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    if report is not None:
        cmd = [sys.executable, __file__, _CHILD, str(report), *argv]
    else:
        cmd = [sys.executable, "-m", "foodvision", *argv]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=work, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return {"wall_s": wall, "cpu_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)}


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == _CHILD:
        return _child(sys.argv[2], sys.argv[3:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", default=["walnut-sort", "rig-simulate", "rig-calibrate", "demo"],
                    choices=["walnut-sort", "rig-simulate", "rig-calibrate", "demo"])
    ap.add_argument("--kernels", type=int, default=15, help="compile times listed per command")
    ap.add_argument("--json", dest="json_out", help="also write the figures to this JSON file")
    args = ap.parse_args()

    results = {}
    with tempfile.TemporaryDirectory(prefix="fv-coldstart-") as td:
        work = Path(td)
        if "rig-calibrate" in args.only:
            _run(["rig", "simulate", "--out", "calrec"], work / "cache-prep", work)
        if "walnut-sort" in args.only:       # the default model, trained once if not cached
            _run(["walnut", "sort", "--simulate", "--seconds", "0.2", "--json", "--out", "prep"],
                 work / "cache-prep", work)
        cmds = {
            "walnut-sort": lambda k: ["walnut", "sort", "--simulate", "--seconds", "2", "--json", "--out", f"sort{k}"],
            "rig-simulate": lambda k: ["rig", "simulate", "--fillets", "2", "--json", "--out", f"sim{k}"],
            "rig-calibrate": lambda k: ["rig", "calibrate", "calrec", "--json", "--out", f"rig{k}.json"],
            "demo": lambda k: ["demo", "--out", f"demo{k}"],
        }
        for name in args.only:
            cache = work / f"cache-{name}"
            cache.mkdir()
            rep = work / f"compile-{name}.json"
            cold = _run(cmds[name]("cold"), cache, work, report=rep)
            warm = _run(cmds[name]("warm"), cache, work)
            comp = json.loads(rep.read_text()) if rep.exists() else {}
            tot = {k: sum(v) for k, v in comp.items()}
            results[name] = {"cold": cold, "warm": warm, "ratio_wall": cold["wall_s"] / warm["wall_s"],
                             "ratio_cpu": cold["cpu_s"] / max(warm["cpu_s"], 1e-9),
                             "compiled_kernels": len(comp),
                             "compile_s": dict(sorted(tot.items(), key=lambda kv: -kv[1]))}
            r = results[name]
            print(f"{name:14s} cold {cold['wall_s']:7.1f} s wall {cold['cpu_s']:7.1f} s CPU   warm "
                  f"{warm['wall_s']:7.1f} s wall {warm['cpu_s']:7.1f} s CPU   ratio {r['ratio_wall']:.2f} (wall) "
                  f"{r['ratio_cpu']:.2f} (CPU)   {len(comp)} kernels compiled", flush=True)
            for k, v in list(r["compile_s"].items())[: args.kernels]:
                print(f"    {v:7.2f} s  {k}  ({len(comp[k])} signature(s))")
    print(f"goal: cold / warm <= 2 for each command; cores {os.cpu_count()}, load average "
          f"{os.getloadavg()[0]:.1f}")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
