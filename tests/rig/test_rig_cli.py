"""``foodvision rig simulate`` and ``foodvision rig calibrate`` end to end (the issue's interface)."""

import json

from click.testing import CliRunner
from tolerances import TOL

from foodvision.cli import main


def test_simulate_then_calibrate_json(tmp_path):
    runner = CliRunner()
    rec = tmp_path / "REC"
    r = runner.invoke(main, ["rig", "simulate", "--out", str(rec), "--seed", "3", "--fillets", "0", "--json"])
    assert r.exit_code == 0, r.output
    sim = json.loads(r.stdout)
    assert sim["n_ticks"] > 50 and (rec / "truth.json").exists() and (rec / "manifest.json").exists()
    # never overwrite silently
    r = runner.invoke(main, ["rig", "simulate", "--out", str(rec), "--seed", "3", "--json"])
    assert r.exit_code != 0 and "--force" in r.output
    rig = tmp_path / "RIG.json"
    r = runner.invoke(main, ["rig", "calibrate", str(rec), "--out", str(rig), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert set(d["errors"]) == {"A1", "A2", "B1", "B2", "xray", "combined"}
    for e in d["errors"].values():
        for unit in ("px", "mm"):
            assert {"mean", "rms", "std", "max"} <= set(e[unit])
    assert d["errors"]["combined"]["mm"]["rms"] <= TOL["rig_combined_rms_mm"]
    assert (tmp_path / "RIG_report" / "index.html").exists()
    saved = json.loads(rig.read_text())
    truth = json.loads((rec / "truth.json").read_text())
    assert set(saved["ccd"]) == set(truth["ccd"]) and "pixel_mm" in saved["xray"]
    r = runner.invoke(main, ["rig", "calibrate", str(rec), "--out", str(rig), "--json"])
    assert r.exit_code != 0 and "--force" in r.output
    r = runner.invoke(main, ["rig", "calibrate", str(tmp_path), "--out", str(tmp_path / "x.json")])
    assert r.exit_code != 0 and "manifest.json" in r.output
