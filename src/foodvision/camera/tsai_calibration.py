"""Tsai's coplanar calibration (section 4.2.2) and a pixel-error refinement.

:func:`calibrate_tsai` estimates a :class:`~foodvision.camera.tsai_model.TsaiCamera`
from one view of a planar target: Tsai's seven steps, then Levenberg-Marquardt
on the pixel re-projection error, with the covariance of the estimate and the
caveats of weak data (:class:`~foodvision.camera.errors.CalibrationWarning`).
Any of ``kappa1``, ``cx``, ``cy`` can be held fixed (at 0 and at the initial
centre) for data that cannot determine them;
:func:`foodvision.camera.tsai_select.select_tsai_model` chooses which.

References
----------
R. Y. Tsai, "A versatile camera calibration technique for high-accuracy 3D
machine vision metrology using off-the-shelf TV cameras and lenses", IEEE J.
Robotics and Automation 3(4), 323-344, 1987. doi:10.1109/JRA.1987.1087109
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from foodvision._validation import as_float_array, check_same_length
from foodvision.camera import _kernels as K
from foodvision.camera._solver import guard_nonfinite, invalid_residuals, solve_lm, stopped_early
from foodvision.camera.errors import CalibrationError, CalibrationWarning
from foodvision.camera.stats import (
    covariance_from_jacobian,
    error_statistics,
    find_outliers,
    flatten_errors,
    input_hash,
)
from foodvision.camera.tsai_diagnostics import undetermined_parameters
from foodvision.camera.tsai_model import TSAI_PARAM_NAMES, SensorConstants, TsaiCamera

__all__ = ["TsaiCalibration", "calibrate_tsai", "FIXABLE_PARAMS"]

logger = logging.getLogger(__name__)

#: parameters :func:`calibrate_tsai` can hold fixed: kappa1 at 0, cx and cy at the initial centre
FIXABLE_PARAMS = ("kappa1", "cx", "cy")


def _check_not_collinear(xy: np.ndarray, name: str, what: str) -> None:
    c = xy - xy.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[0] == 0 or sv[-1] / sv[0] < 1e-6:
        raise CalibrationError(f"{name}: the {what} are collinear (singular values {sv[0]:.3g}, {sv[-1]:.3g}); "
                               "coplanar calibration needs points spread over the plane, not along one line")


def _check_in_frame(px: np.ndarray, sensor: SensorConstants, cx0: float, cy0: float,
                    image_size: tuple[int, int] | None) -> None:
    """Refuse image points and an initial principal point outside the frame, naming the first bad point.

    Columns run over ``0 .. Nfx - 1`` (a frame-grabber line has Nfx pixels); rows over
    ``0 .. height - 1`` with ``image_size = (width, height)``, else ``0 .. 2 Nfx`` (no CCD frame is
    taller than twice its width).  Half a pixel of slack either side: a centroid can sit on the edge.
    """
    if image_size is not None:
        try:
            width, height = (float(v) for v in image_size)
        except (TypeError, ValueError):
            raise ValueError(f"image_size must be (width, height) in pixels, got {image_size!r}") from None
        if not (width >= 1 and height >= 1):
            raise ValueError(f"image_size must be (width, height) >= 1 pixel, got {image_size!r}")
        frame = f"columns 0..{width - 1:g}, rows 0..{height - 1:g}"
    else:
        width, height = float(sensor.nfx), 2.0 * float(sensor.nfx)
        frame = f"columns 0..{width - 1:g} (Nfx = {sensor.nfx:g}), rows 0..{height - 1:g} (2 Nfx: no image size given)"
    bad = (px[:, 0] < -0.5) | (px[:, 0] > width - 0.5) | (px[:, 1] < -0.5) | (px[:, 1] > height - 0.5)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise CalibrationError(f"pixels: {int(bad.sum())} image point(s) lie outside the frame ({frame}), first "
                               f"point {i} at (col {px[i, 0]:.6g}, row {px[i, 1]:.6g}); image points are pixel "
                               "coordinates measured in the image: check the columns' order (Xf = column, "
                               "Yf = row) and the sensor's Nfx")
    if not (0.0 <= cx0 <= width - 1) or not (0.0 <= cy0 <= height - 1):
        raise CalibrationError(f"cx0, cy0 = ({cx0:.6g}, {cy0:.6g}): the initial principal point lies outside the "
                               f"frame ({frame}); pass the image centre")


def _check_unique(P: np.ndarray, px: np.ndarray) -> None:
    """Refuse a target point given more than once: the fit would count it twice and its reported standard
    deviations would shrink by sqrt(k) for a k-fold duplicate, for no new information."""
    _, first, counts = np.unique(P, axis=0, return_index=True, return_counts=True)
    if (counts > 1).any():
        dup = np.flatnonzero((P == P[first[np.argmax(counts > 1)]]).all(axis=1))
        same_px = bool(np.all(px[dup] == px[dup[0]]))
        raise CalibrationError(f"world_points: {int((counts > 1).sum())} target point(s) appear more than once, "
                               f"e.g. rows {dup.tolist()} at {P[dup[0]].tolist()}"
                               f"{' with the same pixel' if same_px else ' (seen at different pixels)'}; give each "
                               "point once (average repeated measurements first): duplicates make the reported "
                               "standard deviations too small by sqrt(k)")


def _check_on_plane_zw0(P: np.ndarray) -> None:
    """Raise a :class:`CalibrationError` saying why ``P`` is not a coplanar target on Zw = 0."""
    scale = float(np.abs(P).max()) or 1.0
    zmax = float(np.abs(P[:, 2]).max())
    if zmax <= 1e-9 * scale:
        return
    c = P - P.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise CalibrationError(f"world_points: the points are coplanar but not on the plane Zw = 0 (|Zw| up to "
                               f"{zmax:.3g} mm); express them in the target plane's frame, with Zw = 0 on the plane")
    n_levels = len(np.unique(np.round(P[:, 2], 9)))
    raise CalibrationError(f"world_points: the points are not coplanar ({n_levels} distinct Zw values, |Zw| up to "
                           f"{zmax:.3g} mm); calibrate_tsai is Tsai's coplanar method and needs every point on Zw = 0. "
                           "Non-coplanar data need Tsai's non-coplanar calibration, which foodvision does not "
                           "implement: calibrate from the points of one planar face (Zw = 0) instead")


def _ty_magnitude(r1p: float, r2p: float, r4p: float, r5p: float) -> float:
    """|Ty| from C = [[r1', r2'], [r4', r5']] (Tsai 1987, appendix; eq. 4.12).

    Eq. 4.12, ``Ty^2 = (Sr - sqrt(Sr^2 - 4 det^2)) / (2 det^2)``, is evaluated in
    its rationalised form ``2 / (Sr + sqrt(Sr^2 - 4 det^2))`` (the same number,
    without cancellation when det is small).  When a whole row or column of C
    vanishes, ``Ty^2 = 1 / (ri'^2 + rj'^2)`` with ri', rj' the elements that do
    not vanish.
    """
    Cm = np.array([[r1p, r2p], [r4p, r5p]])
    cscale = float(np.abs(Cm).max())
    if cscale == 0:
        raise CalibrationError("eq. 4.10 gave C = 0: the points do not determine the rotation")
    small = np.abs(Cm) < 1e-12 * cscale
    if small.all(axis=1).any() or small.all(axis=0).any():
        return 1.0 / math.sqrt(float(np.sum(Cm[~small] ** 2)))
    Sr = r1p ** 2 + r2p ** 2 + r4p ** 2 + r5p ** 2
    det = r1p * r5p - r2p * r4p
    return math.sqrt(2.0 / (Sr + math.sqrt(max(Sr * Sr - 4.0 * det * det, 0.0))))


@dataclass(eq=False)
class TsaiCalibration:
    """Result of :func:`calibrate_tsai`.

    Attributes
    ----------
    camera : TsaiCamera
        The estimate for the chosen objective (default: pixel re-projection).
    objective : {"pixel", "tsai"}
    std : dict
        Standard deviation of each parameter (keys :data:`TSAI_PARAM_NAMES`;
        angles in radians), from ``covariance``.
    covariance : ndarray, shape (10, 10)
        ``sigma^2 (J^T J)^-1`` of the final solve, scaled by the residual
        variance.
    correlation : ndarray, shape (10, 10)
    errors : dict
        :func:`error_statistics` of the pixel distances between the extracted
        and the re-projected (distorted) points, px and mm (mm through
        :meth:`TsaiCamera.mm_per_pixel_on_plane`).  Table 4.1.
    errors_tsai_objective : dict
        Statistics of the eq. 4.20 residual (undistorted sensor plane) of the
        same camera, in undistorted pixels (``px``) and sensor mm
        (``sensor_mm``).
    residuals_px : ndarray, shape (N, 2)
        Re-projected minus extracted pixels.
    distances_px : ndarray, shape (N,)
    sigma_px : float
        A-posteriori per-axis noise estimate of the pixel solve.
    outliers : list of int
        Points beyond 3 robust sigmas (reported, not removed).
    warnings : list of str
        Near-degenerate geometry and other caveats.
    alternatives : dict
        ``{"tsai": {...}, "pixel": {...}}``: camera dict and pixel error
        statistics of both objectives (the report gives both).
    steps : dict
        Intermediate results of the seven steps (linear estimates, step 6).
    condition : float
        Condition number of the column-scaled Jacobian of the final solve.
    input_hash : str
        SHA-256 of the inputs (points, pixels, sensor, initial centre).
    fixed : tuple of str
        Parameters held fixed (``kappa1`` at 0, ``cx``, ``cy`` at the initial
        centre); their std and covariance entries are 0.
    undetermined : list of dict
        Parameters the data do not determine, each ``{"parameter", "std",
        "effect_px", "reason", "fix"}``
        (:func:`~foodvision.camera.tsai_diagnostics.undetermined_parameters`).
    model_selection : dict or None
        How the model was chosen, when it was
        (:func:`~foodvision.camera.tsai_select.select_tsai_model`).
    """

    camera: TsaiCamera
    objective: str
    std: dict[str, float]
    covariance: np.ndarray
    correlation: np.ndarray
    errors: dict
    errors_tsai_objective: dict
    residuals_px: np.ndarray
    distances_px: np.ndarray
    sigma_px: float
    outliers: list[int]
    warnings: list[str]
    alternatives: dict
    steps: dict
    condition: float
    input_hash: str
    param_names: tuple[str, ...] = TSAI_PARAM_NAMES
    fixed: tuple[str, ...] = ()
    undetermined: list[dict] = field(default_factory=list)
    model_selection: dict | None = None

    @property
    def n_points(self) -> int:
        return int(self.residuals_px.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``calib tsai --json`` (camera keys + errors, std, ...)."""
        d = self.camera.to_dict()
        d.update({
            "objective": self.objective,
            "errors": flatten_errors(self.errors),
            "errors_tsai_objective": self.errors_tsai_objective,
            "std": dict(self.std),
            "Tz_over_f": float(self.camera.T[2] / self.camera.f),
            "sigma_px": self.sigma_px,
            "outliers": list(self.outliers),
            "warnings": list(self.warnings),
            "condition": self.condition,
            "alternatives": self.alternatives,
            "n_points": self.n_points,
            "input_hash": self.input_hash,
            "fixed": list(self.fixed),
            "undetermined": [dict(u) for u in self.undetermined],
        })
        if self.model_selection is not None:
            d["model_selection"] = self.model_selection
        return d


def _tsai_residuals(p: np.ndarray, P: np.ndarray, px: np.ndarray, sensor: SensorConstants,
                    jac: bool = False):
    """Eq. 4.20 residuals m_u(f, R, T) - m~_u(kappa1, cx, cy), sensor mm, and Jacobian (2N, 10)."""
    f, k = p[0], p[1]
    R = K.euler_to_matrix(*p[2:5])
    Pc = P @ R.T + p[5:8]
    zc = Pc[:, 2]
    a, b = Pc[:, 0] / zc, Pc[:, 1] / zc
    xd = sensor.dpx * (px[:, 0] - p[8]) / sensor.sx
    yd = sensor.dpy * (px[:, 1] - p[9])
    r2 = xd * xd + yd * yd
    g = 1.0 + k * r2
    res = np.stack([f * a - xd * g, f * b - yd * g], axis=-1)
    if not jac:
        return res.ravel()
    n = len(P)
    J = np.zeros((n, 2, 10))
    J[:, 0, 0], J[:, 1, 0] = a, b
    J[:, 0, 1], J[:, 1, 1] = -xd * r2, -yd * r2
    fz = f / zc
    dmu = np.zeros((n, 2, 3))
    dmu[:, 0, 0] = fz
    dmu[:, 0, 2] = -fz * a
    dmu[:, 1, 1] = fz
    dmu[:, 1, 2] = -fz * b
    for i, dR in enumerate(K.euler_derivatives(*p[2:5])):
        J[:, :, 2 + i] = np.einsum("nik,nk->ni", dmu, P @ dR.T)
    J[:, :, 5:8] = dmu
    # d m~ / d(xd, yd) = g I + 2 k v v^T; d xd/d cx = -dpx/sx, d yd/d cy = -dpy
    A00 = g + 2 * k * xd * xd
    A01 = 2 * k * xd * yd
    A11 = g + 2 * k * yd * yd
    cxs = -sensor.dpx / sensor.sx
    cys = -sensor.dpy
    J[:, 0, 8], J[:, 1, 8] = -A00 * cxs, -A01 * cxs
    J[:, 0, 9], J[:, 1, 9] = -A01 * cys, -A11 * cys
    return res.ravel(), J.reshape(2 * n, 10)


def _pixel_residuals(p: np.ndarray, P: np.ndarray, px: np.ndarray, sensor: SensorConstants, jac: bool = False):
    """Distorted-pixel re-projection residuals (2N,) and their Jacobian (2N, 10)."""
    try:
        cam = TsaiCamera.from_params(sensor, p)
    except ValueError:  # e.g. f <= 0 during an excursion of the optimiser
        return invalid_residuals(2 * len(P), 10, jac)
    proj, J, _ = cam.project_jacobian(P)
    r, J = guard_nonfinite((proj - px).ravel(), J.reshape(2 * len(P), 10))
    return (r, J) if jac else r


def _restricted(fun, base: np.ndarray, free: list[int]):
    """``fun`` of the full parameter vector as a function of the free entries ``free`` (others from ``base``)."""
    def g(q, jac=False):
        p = base.copy()
        p[free] = q
        out = fun(p, jac=jac)
        return (out[0], out[1][:, free]) if jac else out
    return g


def _check_fixed(fixed: Iterable[str]) -> tuple[str, ...]:
    if isinstance(fixed, str):
        fixed = (fixed,)
    fixed = tuple(fixed)
    bad = [f for f in fixed if f not in FIXABLE_PARAMS]
    if bad:
        raise ValueError(f"fixed must name parameters among {FIXABLE_PARAMS}, got {bad!r}")
    return tuple(p for p in FIXABLE_PARAMS if p in fixed)


def _pixel_stats(cam: TsaiCamera, P: np.ndarray, px: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray]:
    res = cam.project(P) - px
    d = np.hypot(res[:, 0], res[:, 1])
    if not np.all(np.isfinite(d)):
        raise CalibrationError("the solution does not image every calibration point (some lie behind the "
                               "camera or beyond the distortion fold); check the correspondences")
    mmpp = cam.mm_per_pixel_on_plane(px)
    mmpp = np.where(np.isfinite(mmpp), mmpp, np.nanmedian(mmpp))
    return error_statistics(d, mmpp), res, d


def calibrate_tsai(world_points, pixels, sensor: SensorConstants, cx0: float, cy0: float, *,
                   objective: str = "pixel", max_nfev: int = 2000,
                   degenerate_tilt_deg: float = 5.0, fixed: Iterable[str] = (),
                   image_size: tuple[int, int] | None = None) -> TsaiCalibration:
    """Tsai's coplanar calibration (section 4.2.2) plus a pixel-error refinement.

    The seven steps as written: (1) distorted sensor coordinates from
    (Xf, Yf) and the initial centre (eq. 4.9); (2) the 5-parameter linear
    solve (eq. 4.10); (3) |Ty| (eq. 4.12, or the vanishing-row case) and its
    sign; (4) r1, r2, r4, r5, Tx (eq. 4.13-4.14) and R completed for coplanar
    data; (5) f and Tz linearly (eq. 4.17-4.18), with Tsai's rule when
    f < 0; (6) Levenberg-Marquardt on f, Tz, kappa1 (eq. 4.19); (7) full LM on
    f, R, T, kappa1, Cx, Cy (eq. 4.20).  Then (8) LM on the pixel
    re-projection error (the maximum-likelihood estimate for image noise),
    which is the default result; ``objective="tsai"`` returns step 7.

    Parameters
    ----------
    world_points : array_like, shape (N, 3)
        Target points, mm, on the plane Zw = 0 (coplanar), N >= 5, not
        collinear.
    pixels : array_like, shape (N, 2)
        Their extracted images (Xf, Yf) = (col, row), pixels.
    sensor : SensorConstants
        dx, dy, Ncx, Nfx, sx (sx stays fixed).
    cx0, cy0 : float
        Initial principal point, pixels (e.g. the image centre).
    objective : {"pixel", "tsai"}
        Which solution :attr:`TsaiCalibration.camera` holds; both are
        reported in :attr:`TsaiCalibration.alternatives`.
    max_nfev : int
        Function-evaluation budget of each LM stage.
    degenerate_tilt_deg : float
        Below this angle between the target plane and the image plane a
        warning says f and Tz cannot be separated.
    fixed : iterable of {"kappa1", "cx", "cy"}, default ()
        Parameters held fixed: ``kappa1`` at 0, ``cx``, ``cy`` at ``cx0``,
        ``cy0`` (pass the sensor centre).  For points that cannot determine
        them; :func:`~foodvision.camera.tsai_select.select_tsai_model`
        chooses from the data.
    image_size : (width, height) or None
        Image size in pixels.  Image points and ``cx0, cy0`` must lie in the frame: columns
        ``0 .. width - 1`` (default ``0 .. Nfx - 1``), rows ``0 .. height - 1`` (default
        ``0 .. 2 Nfx``), with half a pixel of slack.

    Returns
    -------
    TsaiCalibration
        Every caveat in :attr:`TsaiCalibration.warnings` is also raised as a
        :class:`~foodvision.camera.errors.CalibrationWarning`.

    Raises
    ------
    CalibrationError
        Fewer than 5 points, collinear points, points off Zw = 0, image points or
        ``cx0, cy0`` outside the frame, a target point given twice, a singular
        linear system, or no solution imaging every point.
    ValueError
        NaN/inf, wrong shapes, mismatched lengths, unknown objective.

    References
    ----------
    R. Y. Tsai, IEEE J. Robotics and Automation 3(4), 1987,
    doi:10.1109/JRA.1987.1087109 (appendix);
    *Machine Vision Technology for Food Quality and Safety Inspections* (dissertation), 4.2.2.
    """
    if objective not in ("pixel", "tsai"):
        raise ValueError(f"objective must be 'pixel' or 'tsai', got {objective!r}")
    fixed = _check_fixed(fixed)
    if not isinstance(sensor, SensorConstants):
        raise TypeError(f"sensor must be a SensorConstants, got {type(sensor).__name__}")
    P = as_float_array(world_points, "world_points", shape=(None, 3))
    px = as_float_array(pixels, "pixels", shape=(None, 2))
    n = check_same_length(world_points=P, pixels=px)
    cx0 = float(cx0)
    cy0 = float(cy0)
    if not (math.isfinite(cx0) and math.isfinite(cy0)):
        raise ValueError(f"cx0, cy0 must be finite, got {cx0!r}, {cy0!r}")
    if n < 5:
        raise CalibrationError(f"world_points: coplanar Tsai calibration needs at least 5 points, got {n}; give at "
                               "least 5 non-collinear target points (more, spread over the image, calibrate better)")
    _check_on_plane_zw0(P)
    _check_not_collinear(P[:, :2], "world_points", "target points")
    _check_not_collinear(px, "pixels", "image points (target seen edge-on?)")
    _check_in_frame(px, sensor, cx0, cy0, image_size)
    _check_unique(P, px)
    warns: list[str] = []
    steps: dict[str, Any] = {}
    Xw, Yw = P[:, 0], P[:, 1]

    # (1) distorted sensor coordinates, eq. 4.9 (with sx, as in Tsai)
    xd = sensor.dpx * (px[:, 0] - cx0) / sensor.sx
    yd = sensor.dpy * (px[:, 1] - cy0)
    # (2) eq. 4.10
    A = np.column_stack([yd * Xw, yd * Yw, yd, -xd * Xw, -xd * Yw])
    colscale = np.linalg.norm(A, axis=0)
    if np.any(colscale == 0):
        raise CalibrationError("pixels: the linear system of eq. 4.10 is singular (points on an image axis "
                               "through the initial centre?); give a better cx0, cy0 or more spread points")
    sv = np.linalg.svd(A / colscale, compute_uv=False)
    if sv[-1] / sv[0] < 1e-10:
        raise CalibrationError(f"the linear system of eq. 4.10 is nearly singular (condition {sv[0] / sv[-1]:.2e}); "
                               "the points do not constrain the camera: use more, better spread points")
    L = np.linalg.lstsq(A, xd, rcond=None)[0]
    r1p, r2p, txp, r4p, r5p = L
    # (3) |Ty|, eq. 4.12 (or the vanishing row/column case)
    Ty = _ty_magnitude(r1p, r2p, r4p, r5p)
    # sign of Ty: farthest point from the centre, Ty > 0 first
    i = int(np.argmax(xd * xd + yd * yd))
    r1, r2, r4, r5, Tx = r1p * Ty, r2p * Ty, r4p * Ty, r5p * Ty, txp * Ty
    xc = r1 * Xw[i] + r2 * Yw[i] + Tx
    yc = r4 * Xw[i] + r5 * Yw[i] + Ty
    if not (np.sign(xc) == np.sign(xd[i]) and np.sign(yc) == np.sign(yd[i])):
        Ty = -Ty
        r1, r2, r4, r5, Tx = r1p * Ty, r2p * Ty, r4p * Ty, r5p * Ty, txp * Ty
    # (4) complete R for coplanar data, keep it a rotation
    r3 = math.sqrt(max(1.0 - r1 * r1 - r2 * r2, 0.0))
    r6 = -np.sign(r1 * r4 + r2 * r5) * math.sqrt(max(1.0 - r4 * r4 - r5 * r5, 0.0))
    row1, row2 = np.array([r1, r2, r3]), np.array([r4, r5, r6])
    R = K.nearest_rotation(np.stack([row1, row2, np.cross(row1, row2)]))
    steps["linear"] = {"L": L.tolist(), "Ty": Ty, "Tx": Tx}

    # (5) f, Tz: eq. 4.17-4.18 (yd rows, as written)
    def f_tz(R: np.ndarray) -> tuple[float, float]:
        Yc = R[1, 0] * Xw + R[1, 1] * Yw + Ty
        w = R[2, 0] * Xw + R[2, 1] * Yw
        W = np.column_stack([Yc, -yd])
        sol = np.linalg.lstsq(W, w * yd, rcond=None)[0]
        return float(sol[0]), float(sol[1])

    f, Tz = f_tz(R)
    steps["sign_rule_applied"] = bool(f < 0)
    if f < 0:  # Tsai's rule: negate r3, r6, r7, r8 and solve again
        R = R * np.array([[1, 1, -1], [1, 1, -1], [-1, -1, 1]])
        f, Tz = f_tz(R)
    if not f > 0:
        raise CalibrationError(f"the linear estimate of f is not positive ({f:.4g}) even after Tsai's sign rule; "
                               "the data do not fit a camera in front of the target (check correspondences)")
    steps["step5"] = {"f": f, "Tz": Tz, "R": R.tolist()}

    # (6) LM on f, Tz, kappa1 (eq. 4.19); kappa1 stays 0 when fixed
    rx, ry, rz = K.matrix_to_euler(R)
    base = np.array([f, 0.0, rx, ry, rz, Tx, Ty, Tz, cx0, cy0])
    sub = [0, 7] if "kappa1" in fixed else [0, 7, 1]
    tsai_fun = lambda x, jac=False: _tsai_residuals(x, P, px, sensor, jac=jac)  # noqa: E731
    pix_fun = lambda x, jac=False: _pixel_residuals(x, P, px, sensor, jac=jac)  # noqa: E731
    lm6 = solve_lm(_restricted(tsai_fun, base, sub), base[sub], max_nfev)
    p6 = base.copy()
    p6[sub] = lm6.x
    steps["step6"] = {"f": float(p6[0]), "Tz": float(p6[7]), "kappa1": float(p6[1])}

    # (7) full LM on f, R, T, kappa1, Cx, Cy (eq. 4.20), over the parameters not fixed
    free = [i for i, name in enumerate(TSAI_PARAM_NAMES) if name not in fixed]
    lm7 = solve_lm(_restricted(tsai_fun, p6, free), p6[free], max_nfev)
    p7 = p6.copy()
    p7[free] = lm7.x
    if p7[0] <= 0:
        raise CalibrationError("the eq. 4.20 refinement ended at f <= 0; the data do not fit the model")
    cam_tsai = TsaiCamera.from_params(sensor, p7)

    # (8) LM on the pixel re-projection error
    lm8 = solve_lm(_restricted(pix_fun, p7, free), p7[free], max_nfev)
    p8 = p7.copy()
    p8[free] = lm8.x
    cam_pix = TsaiCamera.from_params(sensor, p8)

    stats_t = _pixel_stats(cam_tsai, P, px)[0]
    stats_p = _pixel_stats(cam_pix, P, px)[0]
    if stats_p["px"]["rms"] > stats_t["px"]["rms"] * (1 + 1e-9):
        warns.append("the pixel refinement did not lower the pixel error below the eq. 4.20 solution; "
                     "kept its result anyway (check for outliers)")
    cam = cam_pix if objective == "pixel" else cam_tsai
    p_final = p8 if objective == "pixel" else p7
    r, J = (pix_fun if objective == "pixel" else tsai_fun)(p_final, jac=True)
    cov_free, sigma2, cond = covariance_from_jacobian(J[:, free], r)
    cov = np.zeros((10, 10))
    cov[np.ix_(free, free)] = cov_free
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    std = {name: float(v) for name, v in zip(TSAI_PARAM_NAMES, sd)}
    errors, res_px, dist = _pixel_stats(cam, P, px)
    n_free = len(free)
    sigma_px = float(math.sqrt(float(res_px.ravel() @ res_px.ravel()) / max(2 * n - n_free, 1)))
    # eq. 4.20 residual of the returned camera, in undistorted pixels and sensor mm
    rt = _tsai_residuals(p_final, P, px, sensor).reshape(n, 2)
    rt_px = np.column_stack([rt[:, 0] * sensor.sx / sensor.dpx, rt[:, 1] / sensor.dpy])
    et = error_statistics(np.hypot(rt_px[:, 0], rt_px[:, 1]), 1.0)
    errors_tsai = {"px": et["px"], "sensor_mm": error_statistics(np.hypot(rt[:, 0], rt[:, 1]), 1.0)["px"]}

    # near-degenerate geometry
    tilt = math.degrees(math.acos(min(1.0, abs(float(cam.R[2, 2])))))
    if tilt < degenerate_tilt_deg:
        warns.append(f"target plane within {tilt:.2f} deg of parallel to the image plane: f and Tz cannot be "
                     "separated (only f/Tz is determined); tilt the target")
    c_ftz = float(corr[0, 7])
    if abs(c_ftz) > 0.9999:
        warns.append(f"f and Tz are correlated at {c_ftz:.6f}: they trade off along a flat valley; judge by Tz/f "
                     f"(= {cam.T[2] / cam.f:.4f}) and by the error, not by f alone")
    if cond > 1e10:
        warns.append(f"the final Jacobian is ill-conditioned (condition {cond:.2e}): some parameters are not "
                     "determined by these points")
    if n < 10:
        warns.append(f"only {n} points for {n_free} parameters: the uncertainty estimate rests on {2 * n - n_free} "
                     "degrees of freedom")
    undetermined = undetermined_parameters(cam, std, P, px, sigma_px=sigma_px, condition=cond, fixed=fixed)
    for u in undetermined:
        warns.append(f"{u['parameter']} is not determined by these points: {u['reason']}; {u['fix']}")
    outliers, _ = find_outliers(dist, 2)
    if outliers:
        warns.append(f"{len(outliers)} point(s) beyond 3 robust sigmas: {outliers[:10]}")
    for name, rr in (("step6", lm6), ("step7", lm7), ("pixel", lm8)):
        if stopped_early(rr):
            warns.append(f"LM stage {name} stopped without converging: {rr.message}")
    alternatives = {"tsai": {"camera": cam_tsai.to_dict(), "errors": stats_t},
                    "pixel": {"camera": cam_pix.to_dict(), "errors": stats_p}}
    for w in warns:
        warnings.warn(w, CalibrationWarning, stacklevel=2)
    logger.info("Tsai calibration: %d points, %s fixed, pixel RMS %.4f px, condition %.3g", n,
                ", ".join(fixed) or "nothing", errors["px"]["rms"], cond)
    return TsaiCalibration(
        camera=cam, objective=objective, std=std, covariance=cov, correlation=corr, errors=errors,
        errors_tsai_objective=errors_tsai, residuals_px=res_px, distances_px=dist, sigma_px=sigma_px,
        outliers=outliers, warnings=warns, alternatives=alternatives, steps=steps, condition=cond,
        input_hash=input_hash(P, px, extra=f"{sensor.to_dict()}|{cx0}|{cy0}|{objective}"
                              + (f"|fixed={','.join(fixed)}" if fixed else "")),
        fixed=fixed, undetermined=undetermined)
