"""Thickness-compensated contaminant detection on the X-ray + laser poultry line (issue 4).

* :mod:`~foodvision.xray.stripe`: sub-pixel laser-stripe rows per CCD column.
* :mod:`~foodvision.xray.range`: stripe rows through the LUTs, four cameras fused into one range line,
  registered with the X-ray lines when the laser sheet is off the beam plane.
* :mod:`~foodvision.xray.compensation`: f_XL (eq. 4.2) robust fit, pseudo X-ray, compensated line (eq. 4.3).
* :mod:`~foodvision.xray.detection`: whitened matched filter, random-field threshold, components, detections.
* :mod:`~foodvision.xray.pipeline`: the streaming inspector; :mod:`~foodvision.xray.source` its sources.
* :mod:`~foodvision.xray.evaluate`: scoring against simulator truth (never used by the pipeline).
* ``foodvision rig inspect``: :mod:`~foodvision.xray.cli`.

Conventions: ``docs/conventions.md`` ("Inspection"); usage: ``docs/inspection.md``.
"""

from foodvision.xray.compensation import XLAccumulator, XLMapping, attenuation, compensate, pseudo_xray
from foodvision.xray.detection import (Detection, detect_contaminants, detection_threshold, estimate_smoothness,
                                       euler_threshold, fit_noise_model, orientation_roughness, whitened_filter)
from foodvision.xray.pipeline import Inspector, InspectorConfig, ProductResult
from foodvision.xray.range import (FILLED, MEASURED, UNKNOWN, RangeMapper, SheetRegistration, load_rig_luts,
                                   sheet_tick_offsets)
from foodvision.xray.stripe import detect_stripe, detect_stripe_windows

__all__ = ["XLMapping", "XLAccumulator", "attenuation", "compensate", "pseudo_xray", "Detection",
           "detect_contaminants", "detection_threshold", "euler_threshold", "estimate_smoothness", "whitened_filter",
           "fit_noise_model", "orientation_roughness", "Inspector", "InspectorConfig",
           "ProductResult", "RangeMapper", "SheetRegistration", "sheet_tick_offsets", "load_rig_luts", "MEASURED", "FILLED", "UNKNOWN", "detect_stripe",
           "detect_stripe_windows"]
