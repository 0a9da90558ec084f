"""The rig calibration reports progress as ``progress(done, total)``, logs what each step found, and raises a
:class:`RigCalibrationWarning` for a step it had to leave out."""

import json
import logging

import pytest
from click.testing import CliRunner

from foodvision.cli import main
from foodvision.rig import RigCalibrationWarning, calibrate_rig


class _OnlyCalibrationFrames:
    """The live pass with every CCD frame but the calibration frames dropped (no stripe for the sheet fit)."""

    def __init__(self, src, keep: dict[str, int]):
        self.src, self.keep = src, keep
        self.rig, self.calibration_model, self.ticks, self.cameras = src.rig, src.calibration_model, src.ticks, \
            src.cameras

    def xray_lines(self):
        return self.src.xray_lines()

    def xray_references(self):
        return self.src.xray_references()

    def __iter__(self):
        return iter(self.src)

    def ccd_frame(self, camera, tick):
        from foodvision.io.recording import MissingFrameError

        if self.keep.get(camera) != tick:
            raise MissingFrameError(camera, tick, "not kept")
        return self.src.ccd_frame(camera, tick)


def test_progress_logs_and_a_warning_for_the_sheet_left_out(live_pass, default_calibration, caplog):
    """One calibration of a pass whose belt frames are missing: the laser sheet cannot be fitted."""
    cal, _ = default_calibration
    calls = []
    src = _OnlyCalibrationFrames(live_pass, cal.frames)
    with caplog.at_level(logging.INFO, logger="foodvision.rig.calibrate"):
        with pytest.warns(RigCalibrationWarning, match="coplanarity not estimated"):
            c = calibrate_rig(src, progress=lambda d, t: calls.append((d, t)))
    n_steps = len(live_pass.rig["ccds"]) + 4  # faces, each CCD, X-ray, combined check, laser sheet
    assert calls == [(k, n_steps) for k in range(1, n_steps + 1)]
    msgs = [r.getMessage() for r in caplog.records if r.name == "foodvision.rig.calibrate"]
    assert msgs[0].startswith("faces at ticks")
    for name in c.ccd:
        assert any(m.startswith(f"{name}: ") and "dots, rms" in m for m in msgs)
    assert any(m.startswith("xray: ") for m in msgs) and any(m.startswith("combined check") for m in msgs)
    assert msgs[-1].startswith("coplanarity not estimated")
    assert "error" in c.coplanarity and any(n.startswith("coplanarity not estimated") for n in c.notes)
    assert c.laser_sheet()["applied"] is False
    assert c.frames == cal.frames and set(c.errors) == set(cal.errors)


@pytest.mark.slow
def test_calibrate_cli_with_progress_bar(tmp_path):
    runner = CliRunner()
    rec = tmp_path / "REC"
    r = runner.invoke(main, ["rig", "simulate", "--out", str(rec), "--seed", "5"])
    assert r.exit_code == 0, r.output
    assert "truth in" in r.stdout
    r = runner.invoke(main, ["rig", "calibrate", str(rec), "--out", str(tmp_path / "RIG.json")])
    assert r.exit_code == 0, r.output
    assert "Table 4.1" in r.stdout and "Table 4.3" in r.stdout and "rig: " in r.stdout
    saved = json.loads((tmp_path / "RIG.json").read_text())
    assert set(saved["errors"]) == {"A1", "A2", "B1", "B2", "xray", "combined"}
