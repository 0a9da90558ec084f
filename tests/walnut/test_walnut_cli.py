"""``foodvision walnut synth | evaluate | train | classify`` end to end on a tiny set."""


import pytest
from click.testing import CliRunner
from cliout import json_of
from fault_harness import forge_model

from foodvision.cli import main


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "ds"
    r = CliRunner().invoke(main, ["walnut", "synth", "--out", str(out), "--seed", "2", "--scale", "0.05", "--json"])
    assert r.exit_code == 0, r.output
    summary = json_of(r)
    assert summary["n_images"] == 43 and summary["counts"]["light_meat"] == 11
    return out


def test_synth_refuses_overwrite(data):
    r = CliRunner().invoke(main, ["walnut", "synth", "--out", str(data), "--seed", "2", "--scale", "0.05"])
    assert r.exit_code != 0 and "--force" in r.output


def test_evaluate_json_and_report(data, tmp_path):
    rep = tmp_path / "rep"
    args = ["walnut", "evaluate", str(data), "--trials", "2", "--seed", "1", "--n-jobs", "1", "--json",
            "--out", str(rep)]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    d = json_of(r)
    for key in ("svm_rfe", "svm_all"):
        assert {"n_features", "accuracy", "shell_accuracy", "meat_accuracy"} <= set(d[key])
        assert set(d[key]["accuracy"]) == {"mean", "std"}
    assert set(d["families"]) == {"lbp_var", "gabor", "wavelet", "cs_glcm", "histogram"}
    assert len(d["curve"]) == 56 and set(d["curve"][0]) == {"k", "train_mean", "train_std", "test_mean", "test_std"}
    assert d["top_features"]
    for f in ("index.html", "fig_5_8.png", "shell_recall.png", "samples.png", "results.json", "features.csv"):
        assert (rep / f).is_file(), f
    html = (rep / "index.html").read_text()
    assert "Table 5.3" in html and "99.19" in html and "fig_5_8.png" in html
    r2 = CliRunner().invoke(main, args)
    assert r2.exit_code != 0 and "--force" in r2.output
    assert CliRunner().invoke(main, args + ["--force"]).exit_code == 0


def test_evaluate_bad_folder(tmp_path):
    (tmp_path / "x").mkdir()
    r = CliRunner().invoke(main, ["walnut", "evaluate", str(tmp_path / "x"), "--trials", "1"])
    assert r.exit_code != 0 and "dataset.json" in r.output


def test_train_and_classify(data, tmp_path):
    model = tmp_path / "m.skops"
    r = CliRunner().invoke(main, ["walnut", "train", str(data), "--out", str(model), "--n-features", "4", "--json"])
    assert r.exit_code == 0, r.output
    t = json_of(r)
    assert len(t["feature_names"]) == 4 and len(t["sha256"]) == 64
    assert CliRunner().invoke(main, ["walnut", "train", str(data), "--out", str(model)]).exit_code != 0
    imgs = sorted((data / "images").glob("*.png"))
    shell = [p for p in imgs if "shell" in p.name][:3]
    meat = [p for p in imgs if "meat" in p.name][:3]
    r = CliRunner().invoke(main, ["walnut", "classify", str(model), *map(str, shell + meat), "--json"])
    assert r.exit_code == 0, r.output
    c = json_of(r)
    assert c["model_sha256"] == t["sha256"] and c["errors"] == 0
    labels = [x["label"] for x in c["results"]]
    assert sum(lab == "shell" for lab in labels[:3]) + sum(lab == "meat" for lab in labels[3:]) >= 5
    # a bad image is flagged, the others are still classified, the exit code says so
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"nope")
    r = CliRunner().invoke(main, ["walnut", "classify", str(model), str(bad), str(shell[0]), "--json",
                                  "--shell-recall", "0.99"])
    assert r.exit_code == 1
    c = json_of(r)
    assert [x["status"] for x in c["results"]] == ["error", "ok"] and "bad.png" in c["results"][0]["error"]
    # the model is signed by the trainer's key; an edited one (decision inverted, hash recomputed) is refused
    assert len(t["signer"]) == 16 and c["model_signature"] == {**c["model_signature"], "signature": "valid",
                                                               "signer": t["signer"]}
    forged = forge_model(model, tmp_path / "forged.skops")
    r = CliRunner().invoke(main, ["walnut", "classify", str(forged), str(shell[0]), "--json"])
    assert r.exit_code == 2 and "edited" in r.output and "--allow-unsigned" in r.output
    r = CliRunner().invoke(main, ["walnut", "classify", str(forged), str(shell[0]), "--json", "--allow-unsigned"])
    assert r.exit_code == 0 and json_of(r)["model_signature"]["signature"] == "invalid"
    assert "signature invalid" in r.output  # the warning goes to stderr (click < 8.2 mixes it into output)


def test_evaluate_cv_grids(data):
    args = ["walnut", "evaluate", str(data), "--trials", "1", "--no-families", "--json", "--c-grid", "1,10",
            "--g-grid", "1"]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    cfg = json_of(r)["config"]
    assert cfg["C_grid"] == [1.0, 10.0] and cfg["g_grid"] == [1.0]
    for bad in ("a,b", "1,-1"):
        r = CliRunner().invoke(main, ["walnut", "evaluate", str(data), "--trials", "1", "--c-grid", bad])
        assert r.exit_code != 0 and "--c-grid" in r.output


def test_grid_edge_notes():
    from foodvision.walnut.report import grid_edge_notes

    hp = {"C": {"1.0": 1, "100.0": 3}, "g": {"0.3": 2, "1.0": 2}}
    res = {"config": {"C_grid": [1.0, 10.0, 100.0], "g_grid": [0.3, 1.0, 3.0]}, "n_trials": 4,
           "svm_rfe": {"hyperparameters": hp}, "svm_all": {"hyperparameters": {"C": {"10.0": 4}, "g": {"1.0": 4}}},
           "families": {"histogram": {"hyperparameters": hp}}}
    # C = 100 in 3 of 4 trials is flagged; g = 0.3 in 2 of 4 (not more than half) is not
    assert grid_edge_notes(res) == ["SVM-RFE: C = 100 (3 of 4)", "Histogram based statistics: C = 100 (3 of 4)"]
