"""Tsai's CCD camera: the model and its coplanar calibration, by their public names.

The model (project, unproject, analytic Jacobians) is
:mod:`foodvision.camera.tsai_model`, the calibration
:mod:`foodvision.camera.tsai_calibration`, the choice between the full model
and reduced ones :mod:`foodvision.camera.tsai_select`.

References
----------
R. Y. Tsai, "A versatile camera calibration technique for high-accuracy 3D
machine vision metrology using off-the-shelf TV cameras and lenses", IEEE J.
Robotics and Automation 3(4), 323-344, 1987. doi:10.1109/JRA.1987.1087109
"""

from foodvision.camera.errors import CalibrationError, CalibrationWarning
from foodvision.camera.tsai_calibration import FIXABLE_PARAMS, TsaiCalibration, calibrate_tsai
from foodvision.camera.tsai_model import TSAI_PARAM_NAMES, SensorConstants, TsaiCamera
from foodvision.camera.tsai_select import TSAI_MODELS, select_tsai_model

__all__ = ["SensorConstants", "TsaiCamera", "TsaiCalibration", "calibrate_tsai", "TSAI_PARAM_NAMES",
           "CalibrationError", "CalibrationWarning", "FIXABLE_PARAMS", "select_tsai_model", "TSAI_MODELS"]
