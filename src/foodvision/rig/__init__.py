"""Semi-automatic calibration of the X-ray + laser rig from one pass of the calibration model.

* :func:`calibrate_rig` -- faces in the X-ray image -> CCD frames -> dots -> Tsai per CCD, pin shadows ->
  X-ray camera, combined check, laser/X-ray coplanarity; :class:`RigCalibration` saves ``RIG.json``.
* :mod:`~foodvision.rig.xray_features` -- :func:`find_faces`, :func:`select_frames`, :func:`find_pin_shadows`.
* :mod:`~foodvision.rig.dots` -- :func:`detect_dots`, :func:`match_grid`.
* :mod:`~foodvision.rig.coplanarity` -- :func:`estimate_coplanarity`, :func:`laser_points`.
* :mod:`~foodvision.rig.report` -- :func:`write_report` (tables 4.1-4.3, figures 4.14-4.19).
* :mod:`~foodvision.rig.compare` -- :func:`compare_to_truth` (twin only; pipelines never read truth).

The calibration modules never import :mod:`foodvision.sim` (only ``cli.simulate`` and ``_demo`` drive the twin):
the calibration sees only a source (recording or live twin).
"""

from foodvision.rig.calibrate import (
    RigCalibration,
    RigCalibrationError,
    RigCalibrationWarning,
    calibrate_ccd_from_frame,
    calibrate_rig,
    load_rig_calibration,
)
from foodvision.rig.coplanarity import estimate_coplanarity, laser_points, stripe_peaks
from foodvision.rig.dots import Blobs, DotMatchError, GridMatch, detect_dots, match_grid
from foodvision.rig.xray_features import (
    FaceDetectionError,
    FaceTicks,
    PinShadowError,
    PinShadows,
    find_faces,
    find_pin_shadows,
    select_frames,
)

__all__ = ["RigCalibration", "RigCalibrationError", "RigCalibrationWarning", "calibrate_rig",
           "calibrate_ccd_from_frame", "load_rig_calibration", "estimate_coplanarity", "laser_points", "stripe_peaks",
           "Blobs", "GridMatch", "DotMatchError", "detect_dots", "match_grid", "FaceDetectionError", "FaceTicks",
           "PinShadowError", "PinShadows", "find_faces", "find_pin_shadows", "select_frames"]
