"""The sorter: compiled decision, fail-safe paths, late decisions, audit of every decision."""

import ast
import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.cli import main
from foodvision.io.audit import AuditLog, verify_audit_log
from foodvision.sorter.ejector import NozzleBank
from foodvision.sorter.pipeline import SorterConfig, WalnutSorter, split_touching
from foodvision.sorter.stream import LineBlock

W = 1500
RATE = 5000.0


def _sorter(model, audit=None, **cfg):
    bank = NozzleBank(width_px=W, n_nozzles=64, distance_ticks=750, valve_latency_s=0.01)
    return WalnutSorter(model, bank, nominal_ticks_per_s=RATE, config=SorterConfig(**cfg), audit=audit)


def _blocks(img, n=128):
    return [LineBlock(t0, img[t0:t0 + n], t_end_s=(t0 + n - 1) / RATE, index=i)
            for i, t0 in enumerate(range(0, img.shape[0], n))]


def _run(sorter, img):
    cmds = []
    for b in _blocks(img):
        cmds += sorter.process(b)
    cmds += sorter.finish()
    return cmds


def _empty(n=768):
    rng = np.random.default_rng(0)
    return np.clip(225 + rng.normal(0, 2, (n, W)), 0, 255).astype(np.uint8)


def test_compiled_decision_equals_the_model(model):
    s = _sorter(model)
    assert s._svm is not None
    rng = np.random.default_rng(1)
    sc = model.scaler
    F = sc.mean_ + sc.scale_ * rng.normal(0, 2, (200, len(model.feature_names)))
    got, zmax = s._decision(F)
    ref = model.decision_function_features(F)
    assert np.abs(got - ref).max() < TOL["sorter.decision_abs"]
    assert np.allclose(zmax, np.abs((F - sc.mean_) / sc.scale_).max(axis=1))


def test_threshold_is_the_operating_point(model):
    s = _sorter(model, target_shell_recall=0.95)
    assert s.threshold_ == model.threshold_for_shell_recall(0.95)
    assert _sorter(model, threshold=0.25).threshold_ == 0.25


def test_too_small_fragment_is_rejected(model, tmp_path):
    img = _empty()
    cv2.circle(img, (700, 300), 6, 60, -1)       # a ~2.4 mm chip: 113 px < 300 px minimum
    with AuditLog(tmp_path / "a.jsonl") as log:
        s = _sorter(model, audit=log)
        cmds = _run(s, img)
    recs = [json.loads(x) for x in (tmp_path / "a.jsonl").read_text().splitlines()]
    dec = [r for r in recs if r.get("type") == "decision"]
    assert len(dec) == 1 and dec[0]["decision"] == "reject" and dec[0]["reason"] == "too_small"
    assert dec[0]["score"] is None and len(cmds) == 1 and cmds[0].reason == "too_small"


def test_feature_failure_and_classifier_failure_reject(model, monkeypatch):
    img = _empty()
    cv2.line(img, (100, 100), (100, 500), 40, 1)   # 1 px wide: no interior pixel, features fail
    cv2.ellipse(img, (800, 300), (40, 25), 30, 0, 360, 90, -1)
    s = _sorter(model)
    _run(s, img)
    reasons = sorted(d.reason for d in list(s.recent_rejects))
    assert any(r.startswith("classifier_error") for r in reasons)

    s2 = _sorter(model)

    def boom(F):
        raise RuntimeError("SVM crashed")

    monkeypatch.setattr(s2, "_decision", boom)
    _run(s2, img)
    assert s2.stats["rejected"] == s2.stats["objects"] == 2
    assert all(d.reason.startswith("classifier_error") for d in s2.recent_rejects)


def test_out_of_distribution_is_doubt(model):
    img = _empty()
    cv2.ellipse(img, (800, 300), (40, 25), 30, 0, 360, 90, -1)
    s = _sorter(model, ood_z=1e-6)
    _run(s, img)
    assert [d.reason for d in s.recent_rejects] == ["out_of_distribution"]


def test_bad_block_fires_the_whole_bank(model, tmp_path):
    img = _empty(1024)
    blocks = _blocks(img)
    blocks[3] = LineBlock(blocks[3].tick0, np.zeros((128, W), np.uint8), blocks[3].t_end_s, 3)
    with AuditLog(tmp_path / "a.jsonl") as log:
        s = _sorter(model, audit=log)
        cmds = []
        for b in blocks:
            cmds += s.process(b)
        s.finish()
    region = [c for c in cmds if c.fragment_id == -1]
    assert len(region) == 1
    c = region[0]
    assert (c.nozzle0, c.nozzle1) == (0, 63)
    assert c.open_tick <= 3 * 128 + 750 - 50 and c.close_tick >= 4 * 128 - 1 + 750 - 50
    recs = [json.loads(x) for x in (tmp_path / "a.jsonl").read_text().splitlines()]
    assert [r.get("type") for r in recs].count("region_reject") == 1


@pytest.mark.parametrize("policy", ["reject", "accept"])
def test_late_decision(model, monkeypatch, policy):
    img = _empty()
    cv2.ellipse(img, (800, 300), (40, 25), 30, 0, 360, 90, -1)
    s = _sorter(model, late_policy=policy, threshold=1e9)   # everything would be accepted as meat
    orig = s._classify

    def slow(crops):
        if crops:
            time.sleep(0.25)                                # 1250 ticks: after the open tick
        return orig(crops)

    monkeypatch.setattr(s, "_classify", slow)
    cmds = _run(s, img)
    (d,) = list(s.recent_rejects) if policy == "reject" else [None]
    assert s.stats["late"] == 1
    if policy == "reject":
        # the provisional command sent at detection stands: rejected, in time
        assert d.reason == "late" and len(cmds) == 1 and not cmds[0].late
    else:
        assert s.stats["accepted"] == 1 and cmds == []


def test_object_detected_too_late_is_unejectable(model, tmp_path):
    img = _empty()
    cv2.ellipse(img, (800, 300), (40, 25), 30, 0, 360, 90, -1)
    bank = NozzleBank(width_px=W, n_nozzles=64, distance_ticks=60, valve_latency_s=0.01)   # 12 mm away
    log = AuditLog(tmp_path / "a.jsonl")
    s = WalnutSorter(model, bank, nominal_ticks_per_s=RATE, audit=log)
    cmds = _run(s, img)
    log.close()
    assert s.stats["unejectable"] == 1 and cmds == [] and s.stats["rejected"] == 0
    (rec,) = [json.loads(x) for x in (tmp_path / "a.jsonl").read_text().splitlines() if '"decision"' in x
              and '"type":"decision"' in x]
    assert rec["decision"] == "unejectable" and rec["nozzles"] is None


def test_watershed_splits_two_touching_discs():
    m = np.zeros((80, 140), np.uint8)
    cv2.circle(m, (40, 40), 28, 1, -1)
    cv2.circle(m, (95, 40), 28, 1, -1)
    lab = split_touching(m.astype(bool), min_distance_px=10)
    assert lab.max() == 2
    assert lab[40, 40] != lab[40, 95] and lab[40, 40] > 0 and lab[40, 95] > 0


def test_pipeline_never_imports_the_simulator():
    root = Path(__file__).parents[2] / "src" / "foodvision" / "sorter"
    for name in ("pipeline.py", "stream.py", "ejector.py", "_kernels.py"):
        tree = ast.parse((root / name).read_text())
        mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)] + \
               [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        assert not [m for m in mods if m and m.startswith("foodvision.sim")], name


def test_every_decision_is_logged_and_tampering_is_detected(model, tmp_path):
    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.simulate import simulate_sort

    p = tmp_path / "audit.jsonl"
    with AuditLog(p, fsync=False) as log:
        summary = simulate_sort(0.4, 5, model, line_config=LineConfig(sprite_bank=8), audit=log)
    res = verify_audit_log(p)
    assert res.ok
    lines = p.read_text().splitlines()
    recs = [json.loads(x) for x in lines]
    dec = [r for r in recs if r.get("type") == "decision"]
    assert len(dec) == summary["decisions_logged"] == summary["fragments"] > 20
    for r in dec:
        for k in ("fragment_id", "tick", "position", "score", "decision", "model_sha256", "reason"):
            assert k in r
        assert r["model_sha256"] == model.sha256
    assert len({r["fragment_id"] for r in dec}) == len(dec)
    # flip one reject to accept: the chain breaks at that line, also from the CLI
    i = next(k for k, r in enumerate(recs) if r.get("decision") == "reject")
    tampered = dict(recs[i], decision="accept")
    lines[i] = json.dumps(tampered, sort_keys=True, separators=(",", ":"))
    p.write_text("\n".join(lines) + "\n")
    res = verify_audit_log(p)
    assert not res.ok and res.first_bad_line == i + 1
    r = CliRunner().invoke(main, ["audit", "verify", str(p)])
    assert r.exit_code == 1


@settings(max_examples=30, deadline=None)
@given(bad=st.sampled_from(["nan_time", "none_time", "shape", "dtype", "empty", "3d", "list", "no_tick"]))
def test_malformed_blocks_never_raise(model, bad):
    s = _sorter(model)
    img = _empty(384)
    cv2.ellipse(img, (800, 120), (40, 25), 30, 0, 360, 90, -1)    # an object carried into the bad block
    s.process(LineBlock(0, img[:128], 127 / RATE))
    blk = {"nan_time": LineBlock(128, img[128:256], float("nan")),
           "none_time": LineBlock(128, img[128:256], None),
           "shape": LineBlock(128, img[128:256, :100], 255 / RATE),
           "dtype": LineBlock(128, img[128:256].astype(np.int16), 255 / RATE),
           "empty": LineBlock(128, img[128:128], 255 / RATE),
           "3d": LineBlock(128, np.stack([img[128:256]] * 3, -1), 255 / RATE),
           "list": LineBlock(128, img[128:256].tolist(), 255 / RATE),
           "no_tick": LineBlock(None, img[128:256], 255 / RATE)}[bad]
    cmds = s.process(blk)
    if bad in ("nan_time", "none_time"):
        assert s.stats["timestamps_extrapolated"] == 1 and s.stats["bad_regions"] == 0
    elif bad != "no_tick":
        # the bad block's region is fired over, or (decided too late under load) counted unejectable
        assert any(c.fragment_id == -1 for c in cmds) or s.stats["unejectable_regions"] == 1
    # the stream goes on, and the lines of a block that could not be placed are covered by the gap
    cmds = s.process(LineBlock(256, img[256:], 383 / RATE))
    if bad == "no_tick":
        assert any(c.fragment_id == -1 for c in cmds)


def test_feature_threads_give_the_same_decisions(model):
    img = _empty(640)
    rng = np.random.default_rng(4)
    for _ in range(12):
        c = (int(rng.integers(60, W - 60)), int(rng.integers(40, 600)))
        cv2.ellipse(img, c, (int(rng.integers(15, 40)), int(rng.integers(15, 30))), float(rng.uniform(0, 180)),
                    0, 360, int(rng.integers(40, 160)), -1)
    runs = []
    for n_jobs in (1, 2):
        s = _sorter(model, n_jobs=n_jobs, threshold=-1e9)      # reject all: every decision is kept
        _run(s, img)
        runs.append(sorted((d.fragment_id, d.score) for d in s.recent_rejects))
    assert runs[0] == runs[1] and len(runs[0]) > 3
