"""The walnut package's layout: modules import downward only (no cycle, no import hidden in a
function to dodge one), gamma from the public SVC parameters, one progress protocol."""

import ast
import importlib
from pathlib import Path

import numpy as np
import pytest
import skops.io as sio
from _walnut_fixtures import blobs, small_config
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from tolerances import TOL

from foodvision.selection import resolve_gamma
from foodvision.walnut.model import WalnutModel

ROOT = Path(__file__).parents[2] / "src" / "foodvision"
PACKAGES = ("walnut", "sorter", "texture", "selection")


def _imports(path: Path, package: str) -> tuple[set[str], list[tuple[str, int]]]:
    """Top-level foodvision imports of a module, and the foodvision imports inside functions."""
    tree = ast.parse(path.read_text())
    top: set[str] = set()
    local: list[tuple[str, int]] = []

    def names(node: ast.AST) -> list[str]:
        if isinstance(node, ast.ImportFrom):
            if node.level:                                  # relative: from .x import y
                base = package + ("." + node.module if node.module else "")
                return [base] + [f"{base}.{a.name}" for a in node.names]
            return [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        return [a.name for a in node.names]

    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            top.update(n for n in names(node) if n and n.startswith("foodvision"))
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    local += [(n, node.lineno) for n in names(node) if n and n.startswith("foodvision")]
    return top, local


def _modules(pkg: str) -> dict[str, Path]:
    return {f"foodvision.{pkg}.{p.stem}" if p.stem != "__init__" else f"foodvision.{pkg}": p
            for p in sorted((ROOT / pkg).glob("*.py"))}


def test_no_import_cycle_between_modules_of_these_packages():
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        mods.update(_modules(pkg))
    graph = {}
    for name, path in mods.items():
        top, _ = _imports(path, name.rsplit(".", 1)[0] if path.stem != "__init__" else name)
        graph[name] = {m for m in mods if m != name and any(t == m or t.startswith(m + ".") for t in top)
                       and not (m == name.rsplit(".", 1)[0])}      # a module's own package __init__
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for m in graph[n]:
            if state.get(m) == 1:
                raise AssertionError(f"import cycle: {' -> '.join(stack[stack.index(m):] + [n, m])}")
            if m not in state:
                visit(m, stack + [n])
        state[n] = 2

    for n in graph:
        if n not in state:
            visit(n, [])


def test_model_and_protocol_import_each_other_not_even_lazily():
    for name, other in (("model", "protocol"), ("protocol", "model")):
        top, local = _imports(ROOT / "walnut" / f"{name}.py", "foodvision.walnut")
        assert not [t for t in top if t.startswith(f"foodvision.walnut.{other}")]
        assert not [n for n, _ in local if n.startswith(f"foodvision.walnut.{other}")]
        assert not [(n, ln) for n, ln in local if n.startswith("foodvision.walnut")], name


def test_label_roc_and_cv_helpers_are_importable_from_where_they_were():
    from foodvision.walnut import cv, labels, model, protocol, roc

    assert model.label_to_int is labels.label_to_int and model.CLASS_NAMES is labels.CLASS_NAMES
    assert protocol.cv_select is cv.cv_select and protocol.stratified_split is cv.stratified_split
    assert protocol.DEFAULT_C_GRID is cv.DEFAULT_C_GRID and protocol.DEFAULT_G_GRID is cv.DEFAULT_G_GRID
    assert roc.roc_curve(np.array([1.0, 0.0]), np.array([1, 0]))["shell_recall"].tolist() == [0.0, 1.0, 1.0]


def test_no_module_reads_sklearns_private_gamma():
    for pkg in PACKAGES:
        for path in (ROOT / pkg).glob("*.py"):
            assert "._gamma" not in path.read_text(), path


def _scaled_model(gamma_param, **kw):
    X, y = blobs(30, 4, 2, seed=1)
    sc = StandardScaler().fit(X)
    svc = SVC(C=3.0, gamma=gamma_param).fit(sc.transform(X), y)
    names = ["lbp_0", "lbp_1", "lbp_2", "lbp_3"]
    return X, sc, svc, names


@pytest.mark.parametrize("param", ["scale", "auto"])
def test_model_of_an_svc_with_data_dependent_gamma_needs_the_resolved_value(param):
    X, sc, svc, names = _scaled_model(param)
    with pytest.raises(ValueError, match="depends on the training data"):
        WalnutModel(names, sc, svc)
    g = resolve_gamma(param, sc.transform(X))
    m = WalnutModel(names, sc, svc, gamma=g)
    assert m.gamma == g
    ref = svc.decision_function(sc.transform(X))
    assert np.abs(m.decision_function_features(X) - ref).max() < TOL["walnut.decision_abs"]
    with pytest.raises(ValueError, match="does not reproduce"):
        WalnutModel(names, sc, svc, gamma=3.0 * g)


def test_numeric_gamma_is_the_svcs_own_and_a_different_one_is_refused():
    X, sc, svc, names = _scaled_model(0.4)
    assert WalnutModel(names, sc, svc).gamma == 0.4
    assert WalnutModel(names, sc, svc, gamma=0.4).gamma == 0.4
    with pytest.raises(ValueError, match="differs"):
        WalnutModel(names, sc, svc, gamma=0.5)


def test_a_model_file_without_a_recorded_gamma_still_loads(tmp_path):
    """Files written before the model recorded its gamma hold only the SVC's numeric gamma: same model, same
    content hash."""
    X, sc, svc, names = _scaled_model(0.25)
    y = np.r_[np.zeros(30, int), np.ones(30, int)]
    m = WalnutModel(names, sc, svc, oof_scores=svc.decision_function(sc.transform(X)), oof_labels=y)
    state = m._state()
    del state["gamma"]
    p = tmp_path / "older.skops"
    p.write_bytes(sio.dumps(state))
    back = WalnutModel.load(p)
    assert back.gamma == 0.25 and back.sha256 == m.sha256
    new = m.save(tmp_path / "new.skops")
    assert WalnutModel.load(new).sha256 == m.sha256


def test_long_calls_report_done_and_total():
    from foodvision.walnut.dataset import synthesize
    from foodvision.walnut.protocol import ProtocolConfig, evaluate

    calls = []
    ds = synthesize(3, small_config(6), progress=lambda done, total: calls.append((done, total)))
    assert calls == [(k, len(ds)) for k in range(1, len(ds) + 1)]
    calls.clear()
    F = ds.features(progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (2 * len(ds), 2 * len(ds))
    assert all(t == 2 * len(ds) for _, t in calls) and [d for d, _ in calls] == sorted(d for d, _ in calls)
    calls.clear()
    evaluate(F, ds.labels, config=ProtocolConfig(n_trials=3, families=False, C_grid=(1.0,), g_grid=(1.0,)),
             progress=lambda done, total: calls.append((done, total)))
    assert calls == [(1, 3), (2, 3), (3, 3)]


def test_modules_import_in_any_order():
    import subprocess
    import sys

    for first in ("foodvision.walnut.protocol", "foodvision.walnut.model", "foodvision.walnut.cv",
                  "foodvision.sorter.pipeline", "foodvision.texture.request"):
        code = f"import {first}; import foodvision.walnut.model, foodvision.walnut.protocol"
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
    importlib.import_module("foodvision.walnut.roc")
