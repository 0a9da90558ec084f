"""What a calibration raises and warns: :class:`CalibrationError`, :class:`CalibrationWarning`.

A calibration raises :class:`CalibrationError` when the data cannot give a
camera at all (too few points, collinear points, a singular linear system).
When it gives a camera but the data are weak (near-degenerate geometry,
ill-conditioning, outliers, parameters the points do not determine), it
returns the camera, keeps every caveat in the result's ``warnings`` list and
also raises it through :func:`warnings.warn` as a :class:`CalibrationWarning`,
so that a caller who never reads the list still hears of it (and can turn it
into an error with ``warnings.simplefilter("error", CalibrationWarning)``).
"""

from __future__ import annotations

__all__ = ["CalibrationError", "CalibrationWarning"]


class CalibrationError(ValueError):
    """A calibration cannot be computed from the given data (degenerate or bad input)."""


class CalibrationWarning(UserWarning):
    """A calibration succeeded but the data leave a caveat (weak geometry, undetermined parameters, outliers)."""
