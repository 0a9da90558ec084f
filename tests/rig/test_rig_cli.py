"""``foodvision rig simulate`` and ``foodvision rig calibrate`` end to end (the documented interface)."""

import ast
import json
from pathlib import Path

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
    ph = sim["xray_photons"]  # the photon budget follows from the tube, timing, distance and pixel
    assert ph["kvp"] == 80.0 and ph["tube_current_ma"] > 0 and 1000 < ph["absorbed_through_belt"] < ph["absorbed"]
    # never overwrite silently
    r = runner.invoke(main, ["rig", "simulate", "--out", str(rec), "--seed", "3", "--json"])
    assert r.exit_code != 0 and "--force" in r.output
    rig = tmp_path / "RIG.json"
    # the pipeline never reads the truth: calibrate with truth.json moved away
    hidden = tmp_path / "truth.hidden.json"
    (rec / "truth.json").rename(hidden)
    r = runner.invoke(main, ["rig", "calibrate", str(rec), "--out", str(rig), "--json"])
    hidden.rename(rec / "truth.json")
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


def test_pipeline_modules_do_not_import_the_simulator():
    """Data flows one way: only the CLI's simulate command, the demo and the truth comparison touch sim/truth."""
    import foodvision.rig as rig_pkg
    from foodvision.io import sources

    root = Path(rig_pkg.__file__).parent
    files = [f for f in root.glob("*.py") if f.name not in ("cli.py", "_demo.py", "compare.py")]
    files.append(Path(sources.__file__))
    assert len(files) >= 7
    for f in files:
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                if isinstance(node, ast.Constant) and isinstance(node.value, str):
                    assert node.value != "truth.json", f.name
                continue
            assert not any(n.startswith("foodvision.sim") for n in names), (f.name, names)
