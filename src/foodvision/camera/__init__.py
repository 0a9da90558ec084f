"""Camera models and calibration of the X-ray + laser rig (dissertation chapter 4).

* :class:`TsaiCamera` / :class:`SensorConstants`: Tsai's CCD model with one
  radial distortion term (section 4.2), project / unproject onto the laser
  plane / analytic Jacobians (:mod:`~foodvision.camera.tsai_model`);
  :func:`calibrate_tsai` (:mod:`~foodvision.camera.tsai_calibration`) and
  :func:`undetermined_parameters`, what the points leave undetermined;
  :func:`select_tsai_model`, the model the points support
  (:mod:`~foodvision.camera.tsai_select`).
* :mod:`foodvision.camera.interop`: export to OpenCV, ROS, HALCON and the
  line-scan camera's own format; import from OpenCV.
* :class:`CalibrationError` / :class:`CalibrationWarning`: what a
  calibration raises and warns (:mod:`~foodvision.camera.errors`).
* :class:`LineScanCamera`: the 1-D X-ray line-scan camera of section 4.3 and
  the fan-beam path length of eq. 4.33-4.34.
* :func:`build_ccd_xray_luts`: LUT_POSITION, LUT_PATH and a height LUT for
  every CCD pixel (sections 4.4, 4.5.3).
* :func:`error_statistics`: MEAN / RMS / STD / MAX in pixels and mm (tables
  4.1-4.3); :func:`find_outliers`: points beyond 3 robust sigmas.

Frames, units and pixel origin: ``docs/conventions.md``; the API:
``docs/camera.md``.
"""

from foodvision.camera.errors import CalibrationError, CalibrationWarning
from foodvision.camera.linescan import LINESCAN_PARAM_NAMES, LineScanCalibration, LineScanCamera, calibrate_linescan
from foodvision.camera.lut import CcdXrayLuts, build_ccd_xray_luts
from foodvision.camera.stats import error_statistics, find_outliers, flatten_errors
from foodvision.camera.tsai_calibration import TsaiCalibration, calibrate_tsai
from foodvision.camera.tsai_diagnostics import undetermined_parameters
from foodvision.camera.tsai_model import TSAI_PARAM_NAMES, SensorConstants, TsaiCamera
from foodvision.camera.tsai_select import TSAI_MODELS, select_tsai_model

__all__ = [
    "SensorConstants", "TsaiCamera", "TSAI_PARAM_NAMES", "CalibrationError", "CalibrationWarning",
    "TsaiCalibration", "calibrate_tsai", "undetermined_parameters", "select_tsai_model", "TSAI_MODELS",
    "LineScanCamera", "LINESCAN_PARAM_NAMES", "LineScanCalibration", "calibrate_linescan",
    "CcdXrayLuts", "build_ccd_xray_luts",
    "error_statistics", "flatten_errors", "find_outliers",
]
