"""The sorter's decisions on a fixed seed against a stored reference.

``data/decisions-seed8.json`` holds every decision (box, centroid, area, parts,
score, verdict, reason) of the sorter with the stored model
``data/sorter-reference-model.skops`` on 1.5 s of the default simulated line,
seed 8, 3 % bad blocks, and its region rejects (ticks and reason).  A change of the simulator's
rendering, the segmentation, the texture features or the decision function
that changes a decision fails this test.  Regenerate the reference only for an
intended change of behaviour: ``PYTHONPATH=src:tests python tests/sorter/test_sorter_reference.py``.

The reference records the versions of the numerical libraries that computed it
(``versions``).  With those versions every figure must match to rounding; with others
(e.g. the oldest versions pyproject.toml declares) the segmentation, the region rejects and
the verdicts must match and the scores are not compared: a library's filter or solver may
move a fragment's score (seen: 0.15 on one fragment in 300 with the oldest versions).

The blocks' timestamps are stretched 1000 times, so that no decision is late
on a loaded machine (lateness depends on wall time; only the objects still open at
the end of the stream are decided late); latencies are not compared.
"""

import json
import math
import sys
from pathlib import Path

from tolerances import TOL

from foodvision.io.audit import AuditLog
from foodvision.sim.walnut_line import LineConfig, SimulatedLine
from foodvision.sorter.pipeline import WalnutSorter
from foodvision.sorter.stream import LineBlock
from foodvision.walnut.model import WalnutModel

DATA = Path(__file__).parent / "data"
SEED, SECONDS, BAD = 8, 1.5, 0.03
LIBRARIES = ("numpy", "scipy", "scikit-image", "scikit-learn", "PyWavelets", "opencv-python-headless", "numba")


def library_versions() -> dict[str, str]:
    from importlib.metadata import version

    return {name: version(name) for name in LIBRARIES}


def decisions(audit_path: Path) -> dict:
    """Decisions and region rejects (from the run's audit log at ``audit_path``) of the reference run."""
    model = WalnutModel.load(DATA / "sorter-reference-model.skops")
    cfg = LineConfig(bad_block_rate=BAD)
    # timestamps stretched 1000 times (a belt at 1 mm/s): no decision is late however loaded the machine
    blocks = (LineBlock(b.tick0, b.image, 1000.0 * b.t_end_s, b.index)
              for b in SimulatedLine(cfg, seed=SEED).blocks(SECONDS))
    rows = []
    with AuditLog(audit_path, fsync=False) as audit:
        s = WalnutSorter(model, cfg.nozzle_bank(), nominal_ticks_per_s=cfg.line_rate_hz, mm_per_px=cfg.mm_per_px,
                         audit=audit)
        s.warmup(freeze_gc=False)             # compiled before the first block (a cold cache compiles for minutes)
        for b in blocks:
            s.process(b)
            take(s, rows)
        s.finish()
        take(s, rows)
    regions = [[r["tick0"], r["tick1"], r["reason"]] for r in map(json.loads, audit_path.read_text().splitlines())
               if r.get("type") == "region_reject"]
    return {"seed": SEED, "seconds": SECONDS, "bad_block_rate": BAD, "versions": library_versions(),
            "decisions": rows, "regions": regions}


def take(s: WalnutSorter, rows: list) -> None:
    for d in s.last_decisions:
        rows.append({"fragment_id": d.fragment_id, "box": [d.tick0, d.tick1, d.col0, d.col1],
                     "area_px": d.area_px, "centroid": [float(v) for v in d.centroid], "parts": d.parts,
                     "score": d.score, "part_scores": d.part_scores, "decision": d.decision,
                     "reason": d.reason, "late": bool(d.late), "flags": list(d.flags)})


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is b
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and not math.isfinite(a):
        return isinstance(b, float) and not math.isfinite(b)
    return abs(a - b) <= TOL["sorter.reference_rel"] * max(1.0, abs(b))


def test_decisions_match_the_stored_reference(tmp_path):
    ref = json.loads((DATA / "decisions-seed8.json").read_text())
    got = decisions(tmp_path / "audit.jsonl")
    assert len(got["decisions"]) == len(ref["decisions"]) > 200
    same_libraries = got["versions"] == ref["versions"]
    flipped = []
    for g, r in zip(got["decisions"], ref["decisions"]):
        where = f"fragment {r['fragment_id']}"
        for k in ("fragment_id", "box", "area_px", "parts", "flags"):
            assert g[k] == r[k], f"{where}: {k} {g[k]} != reference {r[k]}"
        assert _close(g["centroid"], r["centroid"]), f"{where}: centroid {g['centroid']} != reference {r['centroid']}"
        if same_libraries:
            for k in ("score", "part_scores"):
                assert _close(g[k], r[k]), f"{where}: {k} {g[k]} != reference {r[k]}"
        # late only at the end of the stream (the objects still open, decided after their open tick)
        if (g["decision"], g["reason"], g["late"]) != (r["decision"], r["reason"], r["late"]):
            flipped.append(where)
    # with other library versions a fragment whose score sits at the threshold may flip
    assert not flipped if same_libraries else len(flipped) <= TOL["sorter.reference_flips_other_libraries"], \
        (flipped, got["versions"], ref["versions"])
    assert got["regions"] == ref["regions"]
    # the reference covers the fail-safe paths, not only the classifier's verdicts
    reasons = {r["reason"] for r in ref["decisions"]}
    assert {"shell", "meat", "truncated"} <= reasons and ref["regions"]


if __name__ == "__main__":
    out = DATA / "decisions-seed8.json"
    if out.exists() and "--force" not in sys.argv:
        sys.exit(f"{out} exists: pass --force to replace the reference")
    import tempfile

    from foodvision.io.atomic import atomic_write_text

    with tempfile.TemporaryDirectory() as td:
        ref = decisions(Path(td) / "audit.jsonl")
    atomic_write_text(out, json.dumps(ref, indent=0) + "\n", overwrite=True)
