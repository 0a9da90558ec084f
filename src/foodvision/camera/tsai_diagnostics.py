"""Which parameters of a Tsai calibration the data do not determine, and what would determine them.

A coplanar view determines ``f`` and ``Tz`` separately only through
perspective (a tilted target), the radial distortion ``kappa1`` only through
points far from the centre, and the principal point ``cx``, ``cy`` only
through both.  On a small, central or untilted target the solver still
returns numbers for them, with large predicted standard deviations.  This
module reads those: a parameter is *undetermined* when the uncertainty of
what it does to the image (over the whole frame, not only where the points
are) is larger than a tolerance in pixels, and the message says which extra
points or views would fix it.

References
----------
R. Y. Tsai, IEEE J. Robotics and Automation 3(4), 323-344, 1987,
doi:10.1109/JRA.1987.1087109 (section on the choice of calibration points).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from foodvision._validation import as_float_array
from foodvision.camera.tsai_model import TsaiCamera

__all__ = ["undetermined_parameters", "frame_corners"]


def frame_corners(camera: TsaiCamera, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """Pixel coordinates (col, row) of the four corners of the frame, shape (4, 2).

    ``image_size`` is ``(width, height)`` in pixels; without it the frame is
    ``Nfx`` pixels wide and twice the principal-point row high.
    """
    if image_size is None:
        w, h = camera.sensor.nfx, max(2.0 * camera.cy + 1.0, 1.0)
    else:
        w, h = float(image_size[0]), float(image_size[1])
    return np.array([[0.0, 0.0], [w - 1, 0.0], [0.0, h - 1], [w - 1, h - 1]])


def undetermined_parameters(camera: TsaiCamera, std: dict, world_points, pixels, *, sigma_px: float,
                            condition: float, fixed: Iterable[str] = (), image_size: tuple[int, int] | None = None,
                            tol_px: float = 1.0, tol_centre: float = 0.01, tol_rel_f: float = 0.1) -> list[dict]:
    """Parameters of a Tsai calibration that the points leave undetermined.

    Parameters
    ----------
    camera : TsaiCamera
        The estimate.
    std : dict
        Predicted standard deviations (keys of :data:`TSAI_PARAM_NAMES`).
    world_points : array_like, shape (N, 3)
        The target points used, mm.
    pixels : array_like, shape (N, 2)
        Their images, (col, row) px.
    sigma_px : float
        A-posteriori noise of the fit, px (reported in the reasons).
    condition : float
        Condition number of the column-scaled Jacobian.
    fixed : iterable of str
        Parameters held fixed (never reported).
    image_size : (width, height), optional
        Frame size in pixels; see :func:`frame_corners`.
    tol_px : float, default 1.0
        A distortion whose uncertainty (one std) moves a frame corner by
        more than this many pixels is undetermined.
    tol_centre : float, default 0.01
        A principal point whose std exceeds this fraction of the frame
        diagonal is undetermined (the offsets of real principal points from
        the sensor centre are a few per cent of the frame).
    tol_rel_f : float, default 0.1
        ``f`` with a relative std above this is undetermined.

    Returns
    -------
    list of dict
        One per undetermined parameter: ``parameter``, ``std`` (its own
        unit), ``effect_px`` (px: one std's effect on the image; relative std
        for ``f``), ``reason`` and ``fix`` (which points or views would
        determine it).
    """
    fixed = set(fixed)
    as_float_array(world_points, "world_points", shape=(None, 3))
    px = as_float_array(pixels, "pixels", shape=(None, 2))
    s = camera.sensor
    corners = frame_corners(camera, image_size)
    centre = np.array([camera.cx, camera.cy])

    def radius_mm(p: np.ndarray) -> np.ndarray:
        return np.hypot(s.dpx * (p[:, 0] - centre[0]) / s.sx, s.dpy * (p[:, 1] - centre[1]))

    r_data = float(radius_mm(px).max())
    r_frame = float(radius_mm(corners).max())
    spread = np.ptp(px, axis=0)
    tilt = math.degrees(math.acos(min(1.0, abs(float(camera.R[2, 2])))))
    out: list[dict] = []
    if "kappa1" not in fixed:
        # displacement of the frame corner by one std of kappa1 (xu = xd (1 + k r^2): d xu = r^3 dk), px
        eff = std["kappa1"] * r_frame ** 3 / min(s.dpx / s.sx, s.dpy)
        if eff > tol_px:
            out.append({"parameter": "kappa1", "std": std["kappa1"], "effect_px": float(eff),
                        "reason": f"one std of kappa1 moves the frame corner by {eff:.3g} px (noise {sigma_px:.3g} "
                                  f"px); the points reach {100 * r_data / r_frame:.0f} % of the corner radius",
                        "fix": "add points toward the image border and corners (radius near the corner's), or hold "
                               "kappa1 = 0"})
    diag = float(np.hypot(*(corners[3] - corners[0])))
    for name, axis in (("cx", 0), ("cy", 1)):
        if name in fixed:
            continue
        if std[name] > tol_centre * diag:
            out.append({"parameter": name, "std": std[name], "effect_px": float(std[name]),
                        "reason": f"std {std[name]:.3g} px, over {100 * tol_centre:.3g} % of the {diag:.0f} px frame "
                                  f"diagonal (noise {sigma_px:.3g} px, condition {condition:.3g}); the "
                                  f"points span {spread[axis]:.0f} px along the {'columns' if axis == 0 else 'rows'} "
                                  f"and the target is tilted {tilt:.1f} deg",
                        "fix": "add points across the whole frame (corners) and tilt the target more (30-60 deg), or "
                               "hold the principal point at the sensor centre"})
    rel_f = std["f"] / camera.f
    if rel_f > tol_rel_f:
        out.append({"parameter": "f", "std": std["f"], "effect_px": float(rel_f),
                    "reason": f"relative std {100 * rel_f:.1f} % with the target tilted {tilt:.1f} deg: f and Tz "
                              "trade off",
                    "fix": "tilt the target more (30-60 deg between target and image planes) or add points at "
                           "another distance; Tz/f stays determined"})
    return out
