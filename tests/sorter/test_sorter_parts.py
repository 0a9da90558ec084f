"""The sorter's parts in their own modules: names importable from the pipeline, the compiled scorer,
the audit log's background fsync driven by the sorter, and the log records of fail-safe events."""

import ast
import logging
from pathlib import Path

import numpy as np
import pytest
from tolerances import TOL

from foodvision.io.audit import AuditLog, verify_audit_log
from foodvision.sorter.ejector import NozzleBank
from foodvision.sorter.pipeline import SorterConfig, WalnutSorter
from foodvision.sorter.stream import LineBlock

W = 1500
RATE = 5000.0
ROOT = Path(__file__).parents[2] / "src" / "foodvision" / "sorter"


def _sorter(model, audit=None, **cfg):
    bank = NozzleBank(width_px=W, n_nozzles=64, distance_ticks=750, valve_latency_s=0.01)
    return WalnutSorter(model, bank, nominal_ticks_per_s=RATE, config=SorterConfig(**cfg), audit=audit)


def _belt(n=256):
    rng = np.random.default_rng(0)
    return np.clip(225 + rng.normal(0, 2, (n, W)), 0, 255).astype(np.uint8)


def test_public_names_stay_importable_from_the_pipeline():
    from foodvision.sorter import (
        config,
        decision,
        latency,
        morphology,
        pipeline,
        scoring,
    )

    assert pipeline.SorterConfig is config.SorterConfig
    assert pipeline.Decision is decision.Decision
    assert pipeline.LatencyHistogram is latency.LatencyHistogram
    assert pipeline.fill_holes is morphology.fill_holes and pipeline.split_touching is morphology.split_touching
    assert pipeline.CompiledRBF is scoring.CompiledRBF
    import foodvision.sorter as S

    assert S.SorterConfig is config.SorterConfig and S.Decision is decision.Decision


def test_no_sorter_module_imports_the_simulator_or_reads_private_sklearn_state():
    for name in ("pipeline.py", "config.py", "decision.py", "latency.py", "morphology.py", "scoring.py",
                 "stream.py", "ejector.py", "_kernels.py"):
        src = (ROOT / name).read_text()
        tree = ast.parse(src)
        mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)] + \
               [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        assert not [m for m in mods if m and m.startswith("foodvision.sim")], name
        assert "._gamma" not in src, name


def test_compiled_scorer_equals_the_model_and_checks_its_input(model):
    from foodvision.sorter.scoring import compile_rbf

    c = compile_rbf(model)
    assert c is not None and c.gamma == model.gamma
    rng = np.random.default_rng(2)
    F = model.scaler.mean_ + model.scaler.scale_ * rng.normal(0, 1.5, (50, len(model.feature_names)))
    got, zmax = c.decision(F)
    assert np.abs(got - model.decision_function_features(F)).max() < TOL["sorter.decision_abs"]
    assert np.allclose(zmax, np.abs((F - model.scaler.mean_) / model.scaler.scale_).max(axis=1))
    with pytest.raises(ValueError, match="F must have shape"):
        c.decision(F[:, :-1])
    with pytest.raises(AttributeError):
        c.gamma = 1.0                       # frozen


def test_compiled_scorer_declines_a_model_it_does_not_reproduce(model):
    """A model whose gamma disagrees with its SVC's decision function is scored by the model's own method."""
    from foodvision.sorter.scoring import compile_rbf

    class Skewed:
        svc, scaler, gamma = model.svc, model.scaler, 2.0 * model.gamma
        decision_function_features = staticmethod(model.decision_function_features)

    assert compile_rbf(Skewed()) is None


def test_sorter_asks_a_background_log_for_fsyncs(model, tmp_path):
    p = tmp_path / "audit.jsonl"
    with AuditLog(p, fsync="background") as log:
        s = _sorter(model, audit=log, audit_sync_blocks=1)
        img = _belt(512)
        for k in range(4):
            s.process(LineBlock(128 * k, img[128 * k:128 * (k + 1)], (128 * k + 127) / RATE, k))
        s.finish()
    assert log.background_syncs >= 1
    res = verify_audit_log(p)
    assert res.ok and res.n_records >= 2           # run_start ... run_end


def test_fail_safe_events_and_state_changes_are_logged(model, caplog):
    s = _sorter(model)
    caplog.set_level(logging.INFO, logger="foodvision.sorter")
    img = _belt(256)
    s.process(LineBlock(0, img[:128], 127 / RATE, 0))
    s.process("not a block")                                        # unplaced
    s.process(LineBlock(128, np.zeros((128, W // 2), np.uint8), 255 / RATE, 1))   # wrong width: bad block
    s.finish()
    msgs = [(r.name, r.levelname, r.getMessage()) for r in caplog.records]
    assert any(n == "foodvision.sorter.pipeline" and lvl == "INFO" and "sorting started" in m for n, lvl, m in msgs)
    assert any(lvl == "WARNING" and "without an encoder count" in m for _, lvl, m in msgs)
    assert any(lvl == "WARNING" and "fired over by the whole bank" in m and "bad_block" in m for _, lvl, m in msgs)
    assert any(lvl == "INFO" and "sorting finished" in m for _, lvl, m in msgs)
    assert any(lvl == "INFO" and "run of" in m and "ended" in m for _, lvl, m in msgs)
    assert all(n.startswith("foodvision.") for n, _, _ in msgs)


def test_a_run_of_fail_safe_events_is_logged_once_not_per_event(model, caplog):
    """A line that keeps failing (here every block without an encoder count) logs the first event and the end
    of the run at INFO and above; the repeats go to DEBUG."""
    s = _sorter(model)
    caplog.set_level(logging.DEBUG, logger="foodvision.sorter")
    img = _belt(128)
    s.process(LineBlock(0, img, 127 / RATE, 0))
    for _ in range(20):
        s.process("not a block")
    s.process(LineBlock(5000, img, 5127 / RATE, 1))     # a placed block (its tick gap is a region event)
    s.process(LineBlock(5128, img, 5255 / RATE, 2))     # a clean block: the runs end
    s.finish()
    unplaced = [r for r in caplog.records if "without an encoder count" in r.getMessage()]
    assert len(unplaced) == 20
    assert [r.levelname for r in unplaced] == ["WARNING"] + ["DEBUG"] * 19
    ended = [r.getMessage() for r in caplog.records if r.levelname == "INFO" and "run of" in r.getMessage()]
    assert any("unplaced_block: run of 20 events ended" in m for m in ended)
    assert s.stats["unplaced_blocks"] == 20


def test_warmup_logs_once_and_leaves_the_sorter_untouched(model, caplog):
    s = _sorter(model)
    caplog.set_level(logging.INFO, logger="foodvision.sorter")
    s.warmup(freeze_gc=False)
    msgs = [r.getMessage() for r in caplog.records]
    assert sum("warmed up" in m for m in msgs) == 1
    assert not any("sorting started" in m or "sorting finished" in m for m in msgs)
    assert s.stats["objects"] == 0 and s.blocks == 0


def test_simulate_sort_reports_done_and_total_blocks(model):
    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.simulate import simulate_sort

    cfg = LineConfig(sprite_bank=4)
    calls = []
    simulate_sort(0.2, 0, model, line_config=cfg, progress=lambda done, total: calls.append((done, total)))
    n = int(np.ceil(0.2 * cfg.line_rate_hz / cfg.block_lines))
    assert calls == [(k, n) for k in range(1, n + 1)]
