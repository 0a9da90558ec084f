"""Parameters of the streaming inspector (:class:`~foodvision.xray.pipeline.Inspector`), frozen and validated."""

from __future__ import annotations

from dataclasses import dataclass, field

from foodvision.xray.detection import DetectorParams
from foodvision.xray.stripe import METHODS

__all__ = ["InspectorConfig", "SAVE_CROPS"]

#: Values of :attr:`InspectorConfig.save_crops`.
SAVE_CROPS = ("rejects", "all", "none")

_D = DetectorParams()
#: The fields of :class:`InspectorConfig` that make its :class:`DetectorParams`.
DETECTOR_FIELDS = tuple(_D.to_dict())


@dataclass(frozen=True)
class InspectorConfig:
    """Parameters of the inspector (all have defaults; see ``docs/inspection.md``).

    Attributes
    ----------
    false_alarm_rate : float
        Nominal rate of noise-only detections per product (random-field
        threshold, see :func:`~foodvision.xray.detection.euler_threshold`); the
        default 1e-2 was chosen on the tuning pass (seed 100), see ``docs/inspection.md``.
        The observed rate of clean products rejected also counts range errors
        at rims and occlusion edges, which are not Gaussian noise
        (``docs/inspection.md``).
    min_size_px : int
        Smallest detection (pixels).
    smooth_sigma_px : float
        Matched-filter sigma (pixels).
    n_orientations : int
        Elongated matched filters for slivers besides the isotropic one (0: isotropic only, the
        default; the bank did not raise bone recall at equal false-positive rate on the tuning passes,
        ``docs/inspection.md``).
    along_px, across_px : float
        Sigmas (pixels) of the elongated filters along and across their long axis.
    hysteresis : float
        Region-growing fraction of the seed threshold.
    registration_px : float
        Range-to-X-ray misregistration (pixels) in the local noise model.
    psf_sigma_px : float or None
        Detector blur (pixels); None: estimated from the first four products.
    degree : int
        Degree of f_XL in D.
    object_mm : float
        Range above which a pixel is product (mm of path).
    object_attenuation : float
        Attenuation above which a pixel is product when the range is unknown (and for the baseline).
    end_gap_ticks : int
        Ticks without product that end a product.
    margin_ticks : int
        Ticks of context kept before and after a product.
    max_object_ticks : int
        Longest product buffered (then inspected in pieces).
    d_min_mm : float
        Rim exclusion: pixels with less meat than this are not searched.
    rim_px : int
        Rim exclusion: the product mask is eroded by this many pixels before searching
        (the range cannot follow the rim's steep flank, seen by no camera).
    baseline_median_px : int
        Window of the X-ray-only background (baseline).
    baseline : bool
        Also run the X-ray-only baseline on every product (the same detector on the uncompensated
        image against a median background; a comparison, it does not enter the decision).  False
        saves about a third of the per-product work; ``baseline_decision`` is then None.
    stripe_method : str
        Sub-pixel estimator for raw windows.
    stripe_min_peak : float
        Grey levels above background for a column to have a stripe.
    stripe_background : float
        Grey level of the background under the stripe in raw windows and frames.
    save_crops : {"rejects", "all", "none"}
        Which product crops are written.
    crop_compresslevel : int
        zlib level (0-9) of the crop files: 0 (the default) stores the arrays uncompressed (about
        1.6x the size of level 6, at a twentieth of the CPU time: the float32 images deflate by
        only ~40 %); 6 is numpy's ``savez_compressed``.
    max_detections : int
        Most detections kept per product (highest scores).
    detector : DetectorParams
        The detector's parameters (``false_alarm_rate``, ``min_size_px``, ``smooth_sigma_px``,
        ``n_orientations``, ``along_px``, ``across_px``, ``hysteresis``, ``max_detections``), built and
        validated from the fields of the same names; not an argument.  To start from a
        :class:`~foodvision.xray.detection.DetectorParams` ``p``:
        ``InspectorConfig(**p.to_dict())`` or ``dataclasses.replace(config, **p.to_dict())``.

    Raises
    ------
    ValueError
        Naming the field, the expected values and the value given.

    Examples
    --------
    >>> import dataclasses
    >>> from foodvision.xray.config import InspectorConfig
    >>> cfg = InspectorConfig(false_alarm_rate=0.02, save_crops="all")
    >>> cfg.detector.false_alarm_rate, cfg.detector.min_size_px
    (0.02, 3)
    >>> dataclasses.replace(cfg, n_orientations=6).detector.n_orientations
    6
    """

    false_alarm_rate: float = _D.false_alarm_rate
    min_size_px: int = _D.min_size_px
    smooth_sigma_px: float = _D.smooth_sigma_px
    n_orientations: int = _D.n_orientations
    along_px: float = _D.along_px
    across_px: float = _D.across_px
    hysteresis: float = _D.hysteresis
    registration_px: float = 0.5
    psf_sigma_px: float | None = None
    degree: int = 2
    object_mm: float = 1.0
    object_attenuation: float = 0.03
    end_gap_ticks: int = 5
    margin_ticks: int = 4
    max_object_ticks: int = 1500
    d_min_mm: float = 1.5
    rim_px: int = 2
    baseline_median_px: int = 15
    baseline: bool = True
    stripe_method: str = "cog"
    stripe_min_peak: float = 20.0
    stripe_background: float = 6.0
    save_crops: str = "rejects"
    crop_compresslevel: int = 0
    max_detections: int = _D.max_detections
    detector: DetectorParams = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        detector = DetectorParams(**{k: getattr(self, k) for k in DETECTOR_FIELDS})  # validates them
        object.__setattr__(self, "detector", detector)
        for k in DETECTOR_FIELDS:  # the validated values (e.g. an integral float count as int)
            object.__setattr__(self, k, getattr(detector, k))
        if self.stripe_method not in METHODS:
            raise ValueError(f"stripe_method must be one of {sorted(METHODS)}, got {self.stripe_method!r}")
        if self.save_crops not in SAVE_CROPS:
            raise ValueError(f"save_crops must be 'rejects', 'all' or 'none', got {self.save_crops!r}")
        if isinstance(self.crop_compresslevel, bool) or not isinstance(self.crop_compresslevel, int) \
                or not 0 <= self.crop_compresslevel <= 9:
            raise ValueError(f"crop_compresslevel must be an int in 0..9 (zlib levels; 0: stored), got "
                             f"{self.crop_compresslevel!r}")
        if not isinstance(self.baseline, bool):
            raise ValueError(f"baseline must be True or False, got {self.baseline!r}")
        if int(self.max_object_ticks) < 16:
            raise ValueError(f"max_object_ticks must be >= 16, got {self.max_object_ticks}")
