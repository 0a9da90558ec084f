"""``foodvision calib tsai|linescan``: JSON keys, tables, errors, --out/--force."""

import json

import numpy as np
from camera_scenes import pins, random_xray
from click.testing import CliRunner
from conftest import DATA
from tolerances import TOL

from foodvision.cli import main

CC = DATA / "tsai-willson" / "cc_cd.dat"
TSAI_ARGS = ["--ncx", "576", "--nfx", "576", "--dx", "0.023", "--dy", "0.023", "--cx", "258", "--cy", "204"]


def test_tsai_json_keys_and_values():
    r = CliRunner().invoke(main, ["calib", "tsai", str(CC), *TSAI_ARGS, "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for k in ("f", "kappa1", "R", "T", "cx", "cy", "sx", "errors", "std"):
        assert k in d
    for k in ("rms_px", "mean_px", "std_px", "max_px"):
        assert k in d["errors"]
    assert np.asarray(d["R"]).shape == (3, 3) and len(d["T"]) == 3
    assert d["errors"]["rms_px"] <= TOL["willson_rms_px"] * (1 + TOL["willson_rms_rel"])
    assert set(d["std"]) >= {"f", "kappa1", "Tz", "cx", "cy"}


def test_tsai_table_and_out(tmp_path):
    out = tmp_path / "ccd.json"
    r = CliRunner().invoke(main, ["calib", "tsai", str(CC), *TSAI_ARGS, "--out", str(out), "--name", "W"])
    assert r.exit_code == 0, r.output
    assert "RMS" in r.output and "Tz/f" in r.output and out.exists()
    r2 = CliRunner().invoke(main, ["calib", "tsai", str(CC), *TSAI_ARGS, "--out", str(out)])
    assert r2.exit_code != 0 and "refusing to overwrite" in r2.output
    r3 = CliRunner().invoke(main, ["calib", "tsai", str(CC), *TSAI_ARGS, "--out", str(out), "--force"])
    assert r3.exit_code == 0


def test_linescan_json_keys(tmp_path):
    cam = random_xray(np.random.default_rng(3))
    P = pins()
    u = cam.project(P) + np.random.default_rng(0).normal(0, 0.3, len(P))
    f = tmp_path / "pins.txt"
    f.write_text("# Xw Yw u\n" + "\n".join(f"{x} {y} {v}" for (x, y), v in zip(P, u)) + "\n")
    r = CliRunner().invoke(main, ["calib", "linescan", str(f), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for k in ("f", "u0", "theta", "tx", "ty", "H", "source_xy", "errors", "pixel_mm", "std"):
        assert k in d
    assert np.asarray(d["H"]).shape == (2, 3) and len(d["source_xy"]) == 2
    assert "rms_px" in d["errors"] and "rms_mm" in d["errors"]
    r = CliRunner().invoke(main, ["calib", "linescan", str(f)])
    assert r.exit_code == 0 and "source-detector" in r.output


def test_bad_point_files(tmp_path):
    f = tmp_path / "p.txt"
    f.write_text("1 2 3\n4 5\n")
    r = CliRunner().invoke(main, ["calib", "linescan", str(f)])
    assert r.exit_code != 0 and "p.txt:2: expected 3 numbers" in r.output
    f.write_text("1 2 x\n")
    r = CliRunner().invoke(main, ["calib", "linescan", str(f)])
    assert r.exit_code != 0 and "not a number" in r.output
    f.write_text("0 0 0 1 1\n1 0 0 2 1\n0 1 0 1 2\n1 1 0 2 2\n")
    r = CliRunner().invoke(main, ["calib", "tsai", str(f), *TSAI_ARGS])
    assert r.exit_code != 0 and "at least 5 points, got 4" in r.output
    r = CliRunner().invoke(main, ["calib", "tsai", str(CC.with_name("ncc_cd.dat")), *TSAI_ARGS, "--json"])
    assert r.exit_code != 0 and "not coplanar" in r.output and "non-coplanar calibration" in r.output
    f.write_text("# nothing\n\n")
    r = CliRunner().invoke(main, ["calib", "tsai", str(f), *TSAI_ARGS])
    assert r.exit_code != 0 and "no points found" in r.output


def test_tsai_model_choice_is_reported_and_saved(tmp_path):
    r = CliRunner().invoke(main, ["calib", "tsai", str(CC), *TSAI_ARGS, "--json", "--out", str(tmp_path / "c.json")])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["model_selection"]["chosen"] == "full" and d["fixed"] == [] and d["undetermined"] == []
    saved = json.loads((tmp_path / "c.json").read_text())
    assert saved["extra"]["model_selection"]["chosen"] == "full"
    r = CliRunner().invoke(main, ["calib", "tsai", str(CC), *TSAI_ARGS, "--model", "fixed-centre", "--json"])
    d2 = json.loads(r.output)
    assert d2["fixed"] == ["cx", "cy"] and d2["cx"] == 258.0 and d2["cy"] == 204.0 and "model_selection" not in d2
    assert d2["errors"]["rms_px"] > d["errors"]["rms_px"]
    r = CliRunner().invoke(main, ["calib", "tsai", str(CC), *TSAI_ARGS])
    assert r.exit_code == 0 and "model: full" in r.output
