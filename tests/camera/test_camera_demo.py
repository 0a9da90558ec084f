"""The camera section of ``foodvision demo`` runs and recovers its truth."""

import json

from rich.console import Console

from foodvision.camera._demo import run
from foodvision.io.calibration import load_calibration


def test_demo_section(tmp_path):
    console = Console(file=open(tmp_path / "log.txt", "w"), width=120)
    summary = run(console=console, out=tmp_path, seed=0, quick=True)
    json.dumps(summary)  # JSON-able
    # estimates within a few predicted standard deviations of the truth
    assert max(abs(v) for v in summary["ccd"]["deviation_sigmas"].values()) < 4
    assert max(abs(v) for v in summary["xray"]["deviation_sigmas"].values()) < 4
    assert load_calibration(tmp_path / "ccd_A1.json").name == "A1"
    assert load_calibration(tmp_path / "xray.json").kind == "linescan"
    assert (tmp_path / "luts.npz").exists()
