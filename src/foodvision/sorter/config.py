"""The parameters of the walnut sorter (:class:`SorterConfig`), checked when made."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SorterConfig", "LATE_POLICIES"]

#: The values of ``SorterConfig.late_policy``.
LATE_POLICIES: tuple[str, ...] = ("reject", "accept")
_LATE_POLICIES = LATE_POLICIES


@dataclass(frozen=True)
class SorterConfig:
    """Parameters of :class:`~foodvision.sorter.pipeline.WalnutSorter`.

    Parameters
    ----------
    target_shell_recall : float
        Operating point: the threshold whose out-of-fold shell recall on the
        model's training data is at least this (0.999: with a few hundred
        training shells, the lowest out-of-fold shell score).
    threshold : float or None
        An explicit decision threshold, overriding ``target_shell_recall``.
    reference_level : float or None
        Grey level the backlight is flat-fielded to; None takes the model's
        ``metadata["reference_level"]`` or 225 (the walnut generator's film).
    fg_threshold : float
        Foreground below this fraction of the backlight (0.9: ~7 noise sigma
        below the film, above the brightest translucent meat).
    speck_area_px : int
        Components smaller than this are sensor noise or dust (12 px = 0.5 mm^2).
    min_area_mm2 : float
        Objects (or parts) smaller than this are too small to classify
        reliably and rejected (12 mm^2, a 4 mm chip).
    max_object_mm : float
        Longest object along the belt; longer is a jam (``oversize``).
    max_single_area_mm2 : float
        An object (or part) larger than the largest single fragment is touching
        fragments that could not be separated: rejected (``cluster``), since a
        shell among them would be scored with the meat's texture.  507 mm^2:
        a 25 mm fragment (the feeder delivers 5-25 mm) is 491 mm^2, plus one
        pixel (0.2 mm) of blur all round its outline (16 mm^2).
    split_touching : bool
        Try to separate touching fragments (watershed) before classifying.
    solidity_split : float
        Objects with solidity (area / convex hull area) below this are taken
        for touching fragments (0.91: on the simulated line 99 % of single
        fragments are above 0.92 and 99 % of touching pairs below 0.91); they
        are split by a watershed, and rejected as ``cluster`` if they cannot be.
    late_policy : {"reject", "accept"}
    ood_z : float
        Doubt: reject when any standardised feature exceeds this in magnitude.
    audit_sync_blocks : int
        Ask the audit log to fsync every this many blocks
        (:meth:`foodvision.io.audit.AuditLog.request_sync`).  Records are
        written to the operating system at every block, so a crash of the
        process loses nothing; with a log opened with ``fsync="background"``
        the fsync runs in a thread off the critical path and bounds what a
        power failure can lose to these blocks.
    n_jobs : int
        Threads for feature extraction (a persistent pool; -1 = all cores).
    """

    target_shell_recall: float = 0.999
    threshold: float | None = None
    reference_level: float | None = None
    fg_threshold: float = 0.9
    speck_area_px: int = 12
    min_area_mm2: float = 12.0
    max_object_mm: float = 80.0
    max_single_area_mm2: float = 507.0
    split_touching: bool = True
    solidity_split: float = 0.91
    late_policy: str = "reject"
    ood_z: float = 10.0
    audit_sync_blocks: int = 8
    n_jobs: int = 1

    def __post_init__(self) -> None:
        if not 0 < self.target_shell_recall <= 1:
            raise ValueError(f"target_shell_recall must be in (0, 1], got {self.target_shell_recall!r}")
        if self.threshold is not None and not math.isfinite(float(self.threshold)):
            raise ValueError(f"threshold must be finite or None, got {self.threshold!r}")
        if self.late_policy not in _LATE_POLICIES:
            raise ValueError(f"late_policy must be one of {_LATE_POLICIES}, got {self.late_policy!r}")
        for name in ("min_area_mm2", "max_object_mm", "max_single_area_mm2", "ood_z"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.solidity_split <= 1:
            raise ValueError(f"solidity_split must be in (0, 1], got {self.solidity_split!r}")
        if not isinstance(self.n_jobs, (int, np.integer)) or self.n_jobs == 0:
            raise ValueError(f"n_jobs must be a non-zero integer (-1 = all cores), got {self.n_jobs!r}")
        if int(self.audit_sync_blocks) < 1:
            raise ValueError(f"audit_sync_blocks must be >= 1, got {self.audit_sync_blocks!r}")

