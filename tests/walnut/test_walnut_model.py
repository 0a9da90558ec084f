"""The trained model: selection, operating points, safe versioned files."""

import numpy as np
import pytest
import skops.io as sio
from _walnut_fixtures import small_dataset, small_features
from tolerances import TOL

from foodvision.texture import FEATURE_NAMES, extract
from foodvision.walnut.model import WalnutModel, label_to_int, train_model
from foodvision.walnut.segmentation import segment_largest


@pytest.fixture(scope="module")
def model():
    F, y = small_features()
    return train_model(F, np.where(y == 1, "shell", "meat"), n_features=4, seed=1)


def test_selected_features_and_scores(model):
    F, y = small_features()
    assert len(model.feature_names) == 4 and set(model.feature_names) <= set(FEATURE_NAMES)
    assert model.scaler.n_features_in_ == 4 and model.svc.n_features_in_ == 4
    cols = [FEATURE_NAMES.index(n) for n in model.feature_names]
    s56 = model.decision_function_features(F)
    ref = model.svc.decision_function(model.scaler.transform(F[:, cols]))
    assert np.abs(s56 - ref).max() < TOL["walnut.decision_abs"]
    assert np.array_equal(s56, model.decision_function_features(F[:, cols]))
    assert np.mean((s56 > 0) == (y == 1)) > 0.9     # it learned something on its own training data
    assert model.oof_scores.shape == y.shape and np.array_equal(model.oof_labels, y)


def test_features_keep_column_order_so_a_full_model_reads_all_56():
    F, y = small_features()
    full = train_model(F, y, n_features=F.shape[1], seed=0)
    assert full.feature_names == tuple(FEATURE_NAMES)
    assert sorted(full.metadata["rfe_order_best_first"]) == sorted(FEATURE_NAMES)
    s = full.decision_function_features(F)
    assert np.abs(s - full.svc.decision_function(full.scaler.transform(F))).max() < TOL["walnut.decision_abs"]
    assert np.mean((s > 0) == (y == 1)) > 0.9


def test_score_fragments_computes_only_the_selected_features(model, monkeypatch):
    ds = small_dataset()
    imgs = [ds.image(i) for i in (0, 20, 40)]
    masks = [segment_largest(im) for im in imgs]
    import foodvision.texture as T

    seen = {}
    real = T.extract_batch

    def spy(images, masks=None, features=None, **kw):
        seen["features"] = list(features)
        return real(images, masks, features=features, **kw)

    monkeypatch.setattr(T, "extract_batch", spy)
    s = model.score_fragments(imgs, masks)
    assert seen["features"] == list(model.feature_names)
    ref = np.array([extract(im, m, features=list(model.feature_names)) for im, m in zip(imgs, masks)])
    assert np.array_equal(s, model.decision_function_features(ref))


def test_operating_point_for_shell_recall(model):
    for target in (0.5, 0.9, 1.0):
        thr = model.threshold_for_shell_recall(target)
        op = model.operating_point(thr)
        assert op["shell_recall"] >= target
    roc = model.roc()
    assert np.all(np.diff(roc["shell_recall"]) >= 0) and np.all(np.diff(roc["meat_loss"]) >= 0)
    assert roc["shell_recall"][-1] == 1.0 and roc["meat_loss"][-1] == 1.0
    with pytest.raises(ValueError, match="target"):
        model.threshold_for_shell_recall(0)


def test_save_load_round_trip(model, tmp_path):
    p = tmp_path / "m.skops"
    model.save(p)
    m2 = WalnutModel.load(p)
    F, _ = small_features()
    assert m2.feature_names == model.feature_names
    assert np.array_equal(m2.decision_function_features(F), model.decision_function_features(F))
    assert m2.sha256 == model.sha256 and len(model.sha256) == 64
    assert m2.metadata["C"] == model.metadata["C"]
    with pytest.raises(FileExistsError):
        model.save(p)
    model.save(p, overwrite=True)


def test_hash_changes_with_content(model):
    F, y = small_features()
    other = train_model(F, y, n_features=3, seed=1)
    assert other.sha256 != model.sha256


def test_load_refuses_untrusted_and_foreign_files(model, tmp_path):
    from sklearn.linear_model import LogisticRegression

    state = model._state()
    state["extra"] = LogisticRegression()
    bad = tmp_path / "bad.skops"
    bad.write_bytes(sio.dumps(state))
    with pytest.raises(ValueError, match="trusted"):
        WalnutModel.load(bad)
    junk = tmp_path / "junk.skops"
    junk.write_bytes(b"PK not a zip")
    with pytest.raises(ValueError, match="not a foodvision model"):
        WalnutModel.load(junk)
    other = tmp_path / "other.skops"
    other.write_bytes(sio.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="not a foodvision walnut model"):
        WalnutModel.load(other)
    old = tmp_path / "old.skops"
    st = model._state()
    st["format_version"] = 99
    old.write_bytes(sio.dumps(st))
    with pytest.raises(ValueError, match="version"):
        WalnutModel.load(old)
    with pytest.raises(FileNotFoundError):
        WalnutModel.load(tmp_path / "none.skops")


def _rewrite_member(src, dst, name, edit):
    import zipfile

    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w") as w:
        for n in z.namelist():
            b = z.read(n)
            w.writestr(n, edit(b) if n == name else b)


def test_load_refuses_edited_and_damaged_files(model, tmp_path):
    import zipfile

    good = tmp_path / "good.skops"
    model.save(good)
    with zipfile.ZipFile(good) as z:
        big = max((n for n in z.namelist() if n.endswith(".npy")), key=lambda n: z.getinfo(n).file_size)
    edited = tmp_path / "edited.skops"      # one bit of the largest array (the support vectors) flipped
    _rewrite_member(good, edited, big, lambda b: b[:-3] + bytes([b[-3] ^ 0x10]) + b[-2:])
    with pytest.raises(ValueError, match="altered or damaged"):
        WalnutModel.load(edited)
    torn = tmp_path / "torn.skops"          # an array cut in half
    _rewrite_member(good, torn, big, lambda b: b[: len(b) // 2])
    with pytest.raises(ValueError, match="torn.skops"):
        WalnutModel.load(torn)
    half = tmp_path / "half.skops"          # the file cut in half
    half.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match="not a foodvision model file"):
        WalnutModel.load(half)
    st = model._state()
    del st["sha256"]
    unhashed = tmp_path / "unhashed.skops"
    unhashed.write_bytes(sio.dumps(st))
    with pytest.raises(ValueError, match="not a complete"):
        WalnutModel.load(unhashed)


def test_nested_out_of_fold_scores_are_not_optimistic():
    """On pure noise the whole recipe scores at chance on unseen folds; keeping the
    selection made on all the data ("fixed") is optimistic (the bias nested removes)."""
    names = [f"f{i}" for i in range(30)]
    acc = {"nested": [], "fixed": []}
    for seed in range(3):
        X = np.random.default_rng(seed).normal(size=(80, 30))
        y = np.r_[np.zeros(40, int), np.ones(40, int)]
        for oof in acc:
            m = train_model(X, y, n_features=2, seed=seed, oof=oof, feature_names=names)
            assert m.metadata["oof"] == oof
            acc[oof].append(m.metadata["oof_accuracy"])
    # 240 pooled out-of-fold decisions at chance: std 0.032, so 0.6 is 3 std above 0.5
    assert np.mean(acc["nested"]) < TOL["walnut.chance_accuracy_max"]
    assert np.mean(acc["fixed"]) > np.mean(acc["nested"])
    with pytest.raises(ValueError, match="oof"):
        train_model(X, y, oof="loo", feature_names=names)


def test_bad_inputs(model):
    with pytest.raises(ValueError, match="columns"):
        model.decision_function_features(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="labels"):
        label_to_int(["shell", "nut"])
    F, y = small_features()
    with pytest.raises(ValueError, match="labels are required"):
        train_model(F)
    with pytest.raises(ValueError, match="n_features"):
        train_model(F, y, n_features=0)
    with pytest.raises(ValueError, match="at least"):
        train_model(F[:6], y[:6])
