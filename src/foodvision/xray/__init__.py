"""Thickness-compensated contaminant detection on the X-ray + laser poultry line.

* :mod:`~foodvision.xray.stripe`: sub-pixel laser-stripe rows per CCD column.
* :mod:`~foodvision.xray.range`: stripe rows through the LUTs, four cameras fused into one range line,
  registered with the X-ray lines when the laser sheet is off the beam plane.
* :mod:`~foodvision.xray.compensation`: f_XL (eq. 4.2) robust fit, pseudo X-ray, compensated line (eq. 4.3).
* :mod:`~foodvision.xray.noise`: the local noise model of the residual; :mod:`~foodvision.xray.threshold`:
  random-field thresholds; :mod:`~foodvision.xray.detection`: whitened matched filter, components,
  detections, and the detector's parameters (:class:`DetectorParams`).
* :mod:`~foodvision.xray.block`: the tick block (:class:`TickBlock`); :mod:`~foodvision.xray.source`: the
  sources that produce blocks.
* :mod:`~foodvision.xray.product`: one product's image, its pure inspection (:func:`inspect_product`) and
  result; :mod:`~foodvision.xray.config`: :class:`InspectorConfig`; :mod:`~foodvision.xray.pipeline`: the
  streaming inspector.
* :mod:`~foodvision.xray.evaluate`: scoring against simulator truth (never used by the pipeline).
* ``foodvision rig inspect``: :mod:`~foodvision.xray.cli`.

Conventions: ``docs/conventions.md`` ("Inspection"); usage: ``docs/inspection.md``.
"""

from foodvision.xray.block import TickBlock
from foodvision.xray.compensation import XLAccumulator, XLMapping, attenuation, compensate, pseudo_xray
from foodvision.xray.config import InspectorConfig
from foodvision.xray.detection import (
    Detection,
    DetectionWarning,
    DetectorParams,
    detect_contaminants,
    detection_threshold,
    estimate_smoothness,
    euler_threshold,
    fit_noise_model,
    orientation_roughness,
    whitened_filter,
)
from foodvision.xray.pipeline import Inspector
from foodvision.xray.product import ProductImage, ProductInspection, ProductResult, inspect_product
from foodvision.xray.range import (
    FILLED,
    MEASURED,
    UNKNOWN,
    RangeMapper,
    SheetRegistration,
    load_rig_luts,
    sheet_tick_offsets,
)
from foodvision.xray.stripe import detect_stripe, detect_stripe_windows

__all__ = ["XLMapping", "XLAccumulator", "attenuation", "compensate", "pseudo_xray", "Detection",
           "DetectionWarning", "DetectorParams", "detect_contaminants", "detection_threshold", "euler_threshold",
           "estimate_smoothness", "whitened_filter", "fit_noise_model", "orientation_roughness", "Inspector",
           "InspectorConfig", "ProductResult", "ProductImage", "ProductInspection", "inspect_product", "TickBlock",
           "RangeMapper", "SheetRegistration", "sheet_tick_offsets", "load_rig_luts", "MEASURED", "FILLED",
           "UNKNOWN", "detect_stripe", "detect_stripe_windows"]
