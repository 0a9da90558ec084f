"""Default model: trained on the simulated line, cached atomically, never trusted when broken."""

import io

from rich.console import Console

from foodvision.sorter.dashboard import Dashboard, accounting_table
from foodvision.sorter.training import ALL_FAMILIES, DEFAULT_CANDIDATE_FAMILIES, default_model, training_set


def test_training_set_is_labelled_from_isolated_segments():
    images, masks, labels = training_set(40, seed=1)
    assert len(images) == len(masks) == len(labels) == 40
    assert set(labels) == {"shell", "meat"}
    for im, m in zip(images, masks):
        assert im.shape == m.shape and m.dtype == bool and m.sum() > 0


def test_default_model_is_cached_and_a_broken_cache_is_retrained(tmp_path):
    logs = []
    m1, p1 = default_model(seed=3, n_fragments=60, cache=tmp_path, log=logs.append)
    assert p1.exists() and any("training" in s for s in logs)
    from foodvision.texture import FEATURE_FAMILIES

    allowed = {n for fam in DEFAULT_CANDIDATE_FAMILIES for n in FEATURE_FAMILIES[fam]}
    assert set(m1.feature_names) <= allowed and len(m1.feature_names) == 6
    assert set(ALL_FAMILIES) == set(FEATURE_FAMILIES) and set(DEFAULT_CANDIDATE_FAMILIES) < set(ALL_FAMILIES)
    cost = m1.metadata["training_cost"]
    assert {"imaging_cpu_s", "features_cpu_s", "fit_cpu_s"} <= set(cost) and all(v >= 0 for v in cost.values())
    logs.clear()
    m2, p2 = default_model(seed=3, n_fragments=60, cache=tmp_path, log=logs.append)
    assert p2 == p1 and m2.sha256 == m1.sha256 and not logs          # loaded, not retrained
    p1.write_bytes(b"not a model")
    m3, _ = default_model(seed=3, n_fragments=60, cache=tmp_path, log=logs.append)
    assert any("unreadable" in s for s in logs) and m3.sha256 == m1.sha256


def test_dashboard_and_table_render(model):
    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.simulate import simulate_sort

    buf = io.StringIO()
    con = Console(file=buf, width=120, force_terminal=False)
    with Dashboard(con, fps=1000) as dash:
        s = simulate_sort(0.2, 0, model, line_config=LineConfig(sprite_bank=4), on_block=dash)
    con.print(accounting_table(s))
    out = buf.getvalue()
    assert "recent rejects" in out and "shell escapes" in out


def test_unknown_candidate_family_is_named():
    import pytest

    from foodvision.sorter.training import train_default_model

    with pytest.raises(ValueError, match="candidate_families"):
        train_default_model(40, candidate_families=("lbp_var", "zernike"))
