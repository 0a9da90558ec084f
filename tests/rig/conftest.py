"""Shared fixtures of the rig tests: one live calibration pass of the default rig, calibrated once."""

import json

import numpy as np
import pytest


@pytest.fixture(scope="session")
def live_pass():
    from foodvision.sim.twin import LiveSource

    return LiveSource.calibration_pass(None, seed=0)


@pytest.fixture(scope="session")
def live_xray(live_pass):
    lines = live_pass.xray_lines()
    dark, bright = live_pass.xray_references()
    return lines, dark, bright


@pytest.fixture(scope="session")
def default_calibration(live_pass):
    from foodvision.rig.calibrate import calibrate_rig

    cal = calibrate_rig(live_pass)
    rig = json.loads(json.dumps(cal.to_dict(), default=lambda o: np.asarray(o).tolist()))
    return cal, rig
