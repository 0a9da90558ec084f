"""The feature request type and the progress protocol of extract_batch."""

import dataclasses

import numpy as np
import pytest
from _texture_strategies import make_case

import foodvision.texture as tex
from foodvision.texture import (
    FEATURE_FAMILIES,
    FEATURE_NAMES,
    FeatureRequest,
    extract_batch,
    resolve_features,
)


def test_resolve_features_returns_a_public_frozen_request():
    r = resolve_features(["hist_mean", "gabor", "lbp_3"])
    assert isinstance(r, FeatureRequest) and type(r).__module__ == "foodvision.texture.request"
    assert r.names == ("hist_mean", *FEATURE_FAMILIES["gabor"], "lbp_3")
    assert r.gabor == (0, 1, 2, 3) and r.do_core
    assert r.core_flags == (True, False, False, False, False, True)
    assert [FEATURE_NAMES[i] for i in r.order] == list(r.names)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.names = ("lbp_0",)
    with pytest.raises(ValueError):
        r.order[0] = 0                                    # shared by the cache: read-only
    assert resolve_features(None).order is None and resolve_features(None).names == FEATURE_NAMES
    assert resolve_features(["hist_mean", "gabor", "lbp_3"]) is r          # cached
    assert FeatureRequest(r.names) == r                                    # equal by names
    assert tex.resolve_features is resolve_features


def test_a_request_made_directly_is_checked():
    assert FeatureRequest(("wavelet_L3",)).gabor is None
    for bad in ((), ("lbp_0", "lbp_0"), ("no_such",), ("gabor",)):
        with pytest.raises(ValueError, match="names must be distinct names from FEATURE_NAMES"):
            FeatureRequest(bad)


def test_no_texture_module_reaches_into_another_modules_private_names():
    import ast
    from pathlib import Path

    root = Path(tex.__file__).parent
    for path in root.glob("*.py"):
        tree = ast.parse(path.read_text())
        modules = {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                   and n.module == "foodvision.texture" for a in n.names}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("foodvision.texture."):
                assert not [a.name for a in node.names if a.name.startswith("_")], f"{path.name}: {node.module}"
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules:
                assert not node.attr.startswith("_") or node.attr.startswith("__"), \
                    f"{path.name}: {node.value.id}.{node.attr}"


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_progress_is_done_and_total_and_only_grows(n_jobs):
    cases = [make_case(30, 30, s, "ellipse", 1.0) for s in range(9)]
    calls = []
    extract_batch([c[0] for c in cases], [c[1] for c in cases], features=["hist_mean"], n_jobs=n_jobs,
                  progress=lambda done, total: calls.append((done, total)))
    assert calls == [(k, 9) for k in range(1, 10)]
    assert np.isfinite(extract_batch([cases[0][0]], [cases[0][1]], features=["hist_mean"])).all()
