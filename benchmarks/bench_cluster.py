"""Benchmark: protocol trials, archive re-inspection and texture features on a Dask LocalCluster.

    python benchmarks/bench_cluster.py [--trials 24] [--recordings 4] [--fillets 6] [--images 512] [--json]

Each of the three batch jobs is run

* locally, as a user runs it without a cluster (``evaluate(n_jobs=1)`` and joblib
  ``n_jobs=2`` for the protocol; one recording after the other for the archive; the
  texture CLI's own loop, one thread, for the features), and
* on a ``distributed.LocalCluster`` of 1 and of 2 worker processes (one thread each),

in the same run, and the speed-up of 2 workers over 1 is printed (goal >= 1.7x on
2 cores for the protocol and the archive).  Results are checked equal to the local
run.  The cluster start-up and one untimed warm-up of each job (each worker process
imports foodvision and loads its compiled kernels once) are not timed: a plant's
cluster is started once.  Wall times on a shared machine are noisy; run it on a quiet one.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits


def _protocol_data(seed: int = 0):
    from foodvision.walnut.dataset import synthesize

    ds = synthesize(seed)
    with threadpool_limits(1):
        return ds.features(n_jobs=2), ds.y


def _strip(res):
    return json.dumps({k: v for k, v in res.items() if k != "seconds"}, sort_keys=True, default=float)


def _make_archive(root: Path, n: int, fillets: int):
    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.rig import default_rig
    from foodvision.sim.twin import RigTwin

    rig = default_rig()
    root.mkdir(parents=True, exist_ok=True)
    recs = []
    for k in range(n):
        twin = RigTwin(rig, seed=100 + k)
        rec = root / f"shift-{k}"
        w = RecordingWriter(rec, rig.public(), None)
        with threadpool_limits(1):
            simulate_fillets(w, twin, fillets, np.random.default_rng(200 + k))
        w.write_json("truth.json", twin.truth())
        w.close()
        recs.append(rec)
    return recs, recs[0] / "truth.json"


def _images(root: Path, n: int):
    from PIL import Image

    rng = np.random.default_rng(0)
    root.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        img = (rng.random((100, 100)) * 180 + 40).astype(np.uint8)
        Image.fromarray(img).save(root / f"frag-{i:04d}.png")
    return root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=24)
    ap.add_argument("--recordings", type=int, default=4)
    ap.add_argument("--fillets", type=int, default=6)
    ap.add_argument("--images", type=int, default=512)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from click.testing import CliRunner

    from foodvision.archive import inspect_archive
    from foodvision.cluster import open_client
    from foodvision.texture.cli import texture
    from foodvision.walnut.protocol import ProtocolConfig, evaluate

    rows: dict[str, dict[str, float]] = {}
    tmp = Path(tempfile.mkdtemp(prefix="bench-cluster-"))
    try:
        F, y = _protocol_data()
        cfg = ProtocolConfig(n_trials=args.trials)
        recs, rigfile = _make_archive(tmp / "archive", args.recordings, args.fillets)
        imgs = _images(tmp / "images", args.images)

        def timed(fn):
            t0 = time.perf_counter()
            out = fn()
            return time.perf_counter() - t0, out

        # warm-up of this process too (compiled kernels loaded once), untimed
        evaluate(F, y, config=ProtocolConfig(n_trials=2, families=False), seed=1)
        inspect_archive(recs[:1], rigfile, tmp / "warm-local", report_html=False)
        CliRunner().invoke(texture, ["features", str(imgs / "frag-0000.png"), "--json", "--out",
                                     str(tmp / "warm-local.csv")])
        t, ref = timed(lambda: evaluate(F, y, config=cfg, seed=0))
        rows["protocol"] = {"local_1": t}
        t, res = timed(lambda: evaluate(F, y, config=cfg, seed=0, n_jobs=2))
        rows["protocol"]["joblib_2"] = t
        t, _ = timed(lambda: inspect_archive(recs, rigfile, tmp / "out-local", report_html=False))
        rows["archive"] = {"local_1": t}
        feat_args = ["features", str(imgs), "--json"]
        t, _ = timed(lambda: CliRunner().invoke(texture, [*feat_args, "--out", str(tmp / "local.csv")]))
        rows["texture"] = {"local_1": t}
        equal = {}
        for n in (1, 2):
            with open_client(n_workers=n, memory_limit=None) as client:
                client.wait_for_workers(n, timeout=120)
                # warm-up, untimed: every worker process imports foodvision and loads its compiled kernels once
                evaluate(F, y, config=ProtocolConfig(n_trials=2 * n, families=False), seed=1, client=client)
                inspect_archive(recs[:n], rigfile, tmp / f"warm-{n}", client=client, report_html=False)
                CliRunner().invoke(texture, ["features", str(imgs / "frag-0000.png"), "--json", "--out",
                                             str(tmp / f"warm-{n}.csv"), "--scheduler", client.scheduler.address])
                t, res = timed(lambda client=client: evaluate(F, y, config=cfg, seed=0, client=client))
                rows["protocol"][f"dask_{n}"] = t
                equal[f"protocol_dask_{n}"] = _strip(res) == _strip(ref)
                t, _ = timed(lambda n=n, client=client: inspect_archive(recs, rigfile, tmp / f"out-{n}",
                                                                        client=client, report_html=False))
                rows["archive"][f"dask_{n}"] = t
                t, r = timed(lambda n=n, client=client: CliRunner().invoke(
                    texture, [*feat_args, "--out", str(tmp / f"d{n}.csv"), "--scheduler", client.scheduler.address]))
                rows["texture"][f"dask_{n}"] = t
                equal[f"texture_dask_{n}"] = (tmp / f"d{n}.csv").read_text() == (tmp / "local.csv").read_text()
        for n in (1, 2):
            equal[f"archive_dask_{n}"] = all(
                (tmp / f"out-{n}" / r.name / "products.json").read_bytes()
                == (tmp / "out-local" / r.name / "products.json").read_bytes() for r in recs)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for _job, r in rows.items():
        r["speedup_2_over_1"] = r["dask_1"] / r["dask_2"]
    doc = {"seconds": rows, "equal_to_local": equal,
           "sizes": {"trials": args.trials, "recordings": args.recordings, "fillets": args.fillets,
                     "images": args.images}}
    if args.json:
        print(json.dumps(doc, indent=1))
        return
    print(f"{'job':10s} {'local':>8s} {'joblib 2':>9s} {'dask 1':>8s} {'dask 2':>8s} {'2 vs 1':>7s}")
    for job, r in rows.items():
        jl = f"{r['joblib_2']:9.2f}" if "joblib_2" in r else f"{'-':>9s}"
        print(f"{job:10s} {r['local_1']:8.2f} {jl} {r['dask_1']:8.2f} {r['dask_2']:8.2f} "
              f"{r['speedup_2_over_1']:6.2f}x")
    print("equal to the local run:", all(equal.values()), equal)


if __name__ == "__main__":
    main()
