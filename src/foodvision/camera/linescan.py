"""The X-ray line-scan camera: a 1-D pinhole camera in the fan-beam plane.

Model (dissertation section 4.3, eq. 4.21-4.22, read with docs/spec-notes.md)::

    x = cos(theta) Xw + sin(theta) Yw + tx        camera x (mm), along the detector
    s = -sin(theta) Xw + cos(theta) Yw + ty       depth along the central ray (mm), > 0 in front
    u' = (-f' x + u0' s) / s = u0' - f' x / s     detector pixels

i.e. ``s (u', 1) = K [R | t] (Xw, Yw, 1)`` with ``K = [[-f', u0'], [0, 1]]``.
World frame: ``docs/conventions.md`` (Y_w down, belt at Y_w = 0, heights
``-Y_w``).  ``f'`` and ``u0'`` are in detector pixels, ``tx``, ``ty`` in mm.
``f' > 0`` when the detector index grows toward -X_w (toward -x); a detector
mounted the other way has ``f' < 0``: the model keeps the sign (it is not an
error) and :attr:`LineScanCamera.index_direction` reports it.

The focal spot is ``-R^T t`` in world coordinates (the text's
``(-tx, -ty)`` holds only for theta = 0).

References
----------
R. I. Hartley, "In defense of the eight-point algorithm", IEEE Trans. Pattern
Analysis and Machine Intelligence 19(6), 580-593, 1997 (the normalisation of
the DLT). doi:10.1109/34.601246

R. Hartley and A. Zisserman, Multiple View Geometry in Computer Vision, 2nd
ed., Cambridge University Press, 2004 (section 4.4: normalised DLT; 6.1:
projective cameras). doi:10.1017/CBO9780511811685
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from foodvision._validation import as_float_array, check_positive, check_same_length
from foodvision.camera._solver import guard_nonfinite, invalid_residuals, solve_lm, stopped_early
from foodvision.camera.errors import CalibrationError, CalibrationWarning
from foodvision.camera.stats import (
    covariance_from_jacobian,
    error_statistics,
    find_outliers,
    flatten_errors,
    input_hash,
)

__all__ = ["LineScanCamera", "LineScanCalibration", "calibrate_linescan", "LINESCAN_PARAM_NAMES"]

logger = logging.getLogger(__name__)

#: parameter order of :meth:`LineScanCamera.project_jacobian` and the covariance.
LINESCAN_PARAM_NAMES = ("f", "u0", "theta", "tx", "ty")


@dataclass(frozen=True)
class LineScanCamera:
    """The X-ray line-scan camera of section 4.3.

    Parameters
    ----------
    f : float
        Effective focal length f' (source-detector distance over the pitch),
        detector pixels; non-zero, signed (see module notes).
    u0 : float
        Principal point u0', detector pixels.
    theta : float
        Angle between the belt and the detector line, radians (small in the
        docs/spec-notes.md frame).
    tx, ty : float
        Translation of ``[R | t]``, mm.
    pixel_mm : float, default 0.4
        Detector pitch, mm per detector pixel (0.4 for the Hamamatsu
        C8750-10FC); converts pixel errors to mm (table 4.2) and ``f'`` to the
        source-detector distance ``|f'| pixel_mm``.
    """

    f: float
    u0: float
    theta: float
    tx: float
    ty: float
    pixel_mm: float = 0.4

    def __post_init__(self) -> None:
        for name in ("f", "u0", "theta", "tx", "ty"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
            object.__setattr__(self, name, v)
        if self.f == 0.0:
            raise ValueError("f must be non-zero (the focal length in detector pixels; its sign gives the "
                             "detector's index direction)")
        object.__setattr__(self, "pixel_mm", check_positive(self.pixel_mm, "pixel_mm"))

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_geometry(cls, source_xy, detector_origin_xy, detector_direction, pixel_mm: float = 0.4
                      ) -> LineScanCamera:
        """The camera of a physical layout in the beam plane.

        Parameters
        ----------
        source_xy : array_like, shape (2,)
            Focal spot (X_w, Y_w), mm (above the belt: Y_w < 0).
        detector_origin_xy : array_like, shape (2,)
            World position of the centre of detector pixel 0, mm.
        detector_direction : array_like, shape (2,)
            Direction in which the detector index grows (normalised here).
        pixel_mm : float
            Detector pitch, mm.

        Returns
        -------
        LineScanCamera
            Pixel ``u`` of the detector is at
            ``detector_origin_xy + u * pixel_mm * unit(detector_direction)``;
            ``project`` of that point returns ``u``.

        Notes
        -----
        The principal axis is the perpendicular from the source onto the
        detector line (unit ``n``), ``theta = atan2(-n_x, n_y)``; the camera x
        axis is ``a = (n_y, -n_x)``.  With ``d`` the source-detector distance
        and ``sigma = a . e = +-1`` for the detector direction ``e``:
        ``f' = -sigma d / pixel_mm``, ``u0' = -sigma (a . (O - S)) / pixel_mm``,
        ``t = -R S``.
        """
        S = as_float_array(source_xy, "source_xy", shape=(2,))
        O = as_float_array(detector_origin_xy, "detector_origin_xy", shape=(2,))
        e = as_float_array(detector_direction, "detector_direction", shape=(2,))
        pixel_mm = check_positive(pixel_mm, "pixel_mm")
        if np.linalg.norm(e) == 0:
            raise ValueError("detector_direction must be a non-zero vector")
        e = e / np.linalg.norm(e)
        v = O - S
        perp = v - (v @ e) * e
        d = float(np.linalg.norm(perp))
        if d < 1e-9 * max(1.0, float(np.linalg.norm(v))):
            raise ValueError("source_xy lies on the detector line: no projection is defined")
        n = perp / d
        theta = math.atan2(-n[0], n[1])
        a = np.array([n[1], -n[0]])
        sigma = float(np.sign(a @ e))
        f = -sigma * d / pixel_mm
        u0 = -sigma * float(a @ v) / pixel_mm
        Rm = np.array([[math.cos(theta), math.sin(theta)], [-math.sin(theta), math.cos(theta)]])
        t = -Rm @ S
        return cls(f=f, u0=u0, theta=theta, tx=float(t[0]), ty=float(t[1]), pixel_mm=pixel_mm)

    @classmethod
    def from_params(cls, params, pixel_mm: float = 0.4) -> LineScanCamera:
        """From a vector ordered as :data:`LINESCAN_PARAM_NAMES`."""
        p = np.asarray(params, dtype=np.float64)
        return cls(*p[:5], pixel_mm=pixel_mm)

    # ----------------------------------------------------------------- properties
    @property
    def params(self) -> np.ndarray:
        return np.array([self.f, self.u0, self.theta, self.tx, self.ty])

    @property
    def R(self) -> np.ndarray:
        """2 x 2 rotation of ``[R | t]`` (world -> xray frame)."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[c, s], [-s, c]])

    @property
    def t(self) -> np.ndarray:
        return np.array([self.tx, self.ty])

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix ``[[-f', u0'], [0, 1]]``."""
        return np.array([[-self.f, self.u0], [0.0, 1.0]])

    @property
    def H(self) -> np.ndarray:
        """The 2 x 3 homography ``K [R | t]`` (eq. 4.22), scaled so row 2 is ``(-sin, cos, ty)``."""
        return self.K @ np.column_stack([self.R, self.t])

    @property
    def source_xy(self) -> np.ndarray:
        """Focal spot in world coordinates, ``-R^T t`` (mm), shape (2,)."""
        return -self.R.T @ self.t

    @property
    def source_detector_mm(self) -> float:
        """Source-to-detector distance ``|f'| * pixel_mm``, mm."""
        return abs(self.f) * self.pixel_mm

    @property
    def index_direction(self) -> str:
        """``"-x"`` if the detector index grows toward -x (f' > 0, the text's case), else ``"+x"``."""
        return "-x" if self.f > 0 else "+x"

    # ----------------------------------------------------------------- projection
    def to_camera(self, xy) -> np.ndarray:
        """World (Xw, Yw) mm -> xray frame (x, s) mm, (N, 2)."""
        p = as_float_array(xy, "xy", shape=(None, 2))
        return p @ self.R.T + self.t

    def depth(self, xy) -> np.ndarray:
        """Depth ``s`` of world points along the central ray, mm, (N,); > 0 in front of the source."""
        return self.to_camera(xy)[:, 1]

    def project(self, xy) -> np.ndarray:
        """Project beam-plane points to the detector (eq. 4.22).

        Parameters
        ----------
        xy : array_like, shape (N, 2)
            (Xw, Yw), mm.

        Returns
        -------
        ndarray, shape (N,)
            u' in detector pixels (sub-pixel); NaN for points not in front of
            the source (s <= 0).
        """
        c = self.to_camera(xy)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(c[:, 1] > 0, c[:, 1], np.nan)
            return self.u0 - self.f * c[:, 0] / s

    def project_jacobian(self, xy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Projection with analytic Jacobians.

        Returns
        -------
        u : ndarray, shape (N,)
        J_params : ndarray, shape (N, 5)
            du/d(f, u0, theta, tx, ty).
        J_points : ndarray, shape (N, 2)
            du/d(Xw, Yw).
        """
        p = as_float_array(xy, "xy", shape=(None, 2))
        c, sn = math.cos(self.theta), math.sin(self.theta)
        x = c * p[:, 0] + sn * p[:, 1] + self.tx
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where((-sn * p[:, 0] + c * p[:, 1] + self.ty) > 0, -sn * p[:, 0] + c * p[:, 1] + self.ty,
                         np.nan)
            q = x / s
        u = self.u0 - self.f * q
        dx_dth = -sn * p[:, 0] + c * p[:, 1]
        ds_dth = -c * p[:, 0] - sn * p[:, 1]
        Jp = np.empty((len(p), 5))
        Jp[:, 0] = -q
        Jp[:, 1] = 1.0
        Jp[:, 2] = -self.f * (dx_dth * s - x * ds_dth) / (s * s)
        Jp[:, 3] = -self.f / s
        Jp[:, 4] = self.f * x / (s * s)
        Jx = np.empty((len(p), 2))
        Jx[:, 0] = -self.f * (c * s + x * sn) / (s * s)
        Jx[:, 1] = -self.f * (sn * s - x * c) / (s * s)
        return u, Jp, Jx

    def unproject(self, u) -> np.ndarray:
        """Unit ray directions from the source for detector coordinates.

        Parameters
        ----------
        u : array_like, shape (N,)
            Detector pixels.

        Returns
        -------
        ndarray, shape (N, 2)
            Unit (dXw, dYw) directions in the beam plane, pointing away from the
            source (increasing depth s): the point ``source_xy + lam * dir``,
            ``lam > 0``, projects to ``u``.
        """
        u = as_float_array(u, "u", ndim=1)
        dc = np.stack([(self.u0 - u) / self.f, np.ones_like(u)], axis=-1)
        dw = dc @ self.R  # R^T dc
        return dw / np.linalg.norm(dw, axis=1, keepdims=True)

    def path_length(self, xy_surface) -> np.ndarray:
        """X-ray path length through a solid object from its top surface to the belt.

        Eq. 4.33-4.34: the ray from the focal spot S through the surface point
        M meets the belt ``Y_w = 0`` at ``M_o = S + t (M - S)``,
        ``t = -S_y / (M_y - S_y)``; ``D = |M - M_o| = (t - 1) |M - S|``.

        Parameters
        ----------
        xy_surface : array_like, shape (N, 2)
            Surface points (Xw, Yw), mm; heights are ``-Yw``.

        Returns
        -------
        ndarray, shape (N,)
            D in mm: 0 for a point on or below the belt (no material above
            the belt), NaN for a point not below the source (Yw <= S_y).
        """
        M = as_float_array(xy_surface, "xy_surface", shape=(None, 2), finite=False)
        S = self.source_xy
        dy = M[:, 1] - S[1]
        with np.errstate(invalid="ignore", divide="ignore"):
            # (t - 1) = -M_y / (M_y - S_y)
            tm1 = -M[:, 1] / dy
            D = tm1 * np.hypot(M[:, 0] - S[0], dy)
        D = np.where(dy > 0, np.where(M[:, 1] >= 0, 0.0, D), np.nan)
        return D

    # ----------------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """Keys of ``calib linescan --json``: f, u0, theta, tx, ty, H, source_xy, pixel_mm."""
        return {"f": self.f, "u0": self.u0, "theta": self.theta, "tx": self.tx, "ty": self.ty,
                "H": self.H.tolist(), "source_xy": self.source_xy.tolist(), "pixel_mm": self.pixel_mm,
                "index_direction": self.index_direction}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LineScanCamera:
        """Inverse of :meth:`to_dict` (``H`` and ``source_xy`` are derived, ignored on load)."""
        missing = [k for k in ("f", "u0", "theta", "tx", "ty") if k not in d]
        if missing:
            raise KeyError(f"line-scan camera dict lacks key(s) {missing}; expected the keys of "
                           "LineScanCamera.to_dict()")
        return cls(d["f"], d["u0"], d["theta"], d["tx"], d["ty"], pixel_mm=d.get("pixel_mm", 0.4))


# ============================================================================= calibration


@dataclass(eq=False)
class LineScanCalibration:
    """Result of :func:`calibrate_linescan`.

    Attributes
    ----------
    camera : LineScanCamera
        LM-refined estimate (detector-pixel error).
    camera_linear : LineScanCamera
        The closed-form estimate of eq. 4.28-4.32 from the normalised DLT.
    H_dlt : ndarray, shape (2, 3)
        The DLT homography, scaled so ``h4^2 + h5^2 = 1`` with the sign that
        puts every point in front of the source.
    std : dict
        Standard deviations of f, u0 (px), theta (rad), tx, ty (mm) and of the
        focal spot ``source_x``, ``source_y`` (mm).
    covariance : ndarray, shape (5, 5)
    correlation : ndarray, shape (5, 5)
    errors : dict
        :func:`error_statistics` of ``|u - u_hat|``, px and mm (mm through the
        detector pitch ``pixel_mm``, as in table 4.2).
    residuals_px : ndarray, shape (N,)
        Re-projected minus extracted u.
    sigma_px : float
        A-posteriori noise estimate.
    outliers : list of int
    warnings : list of str
    condition : float
    input_hash : str
    """

    camera: LineScanCamera
    camera_linear: LineScanCamera
    H_dlt: np.ndarray
    std: dict[str, float]
    covariance: np.ndarray
    correlation: np.ndarray
    errors: dict
    residuals_px: np.ndarray
    sigma_px: float
    outliers: list[int]
    warnings: list[str]
    condition: float
    input_hash: str
    param_names: tuple[str, ...] = LINESCAN_PARAM_NAMES

    @property
    def n_points(self) -> int:
        return int(self.residuals_px.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``calib linescan --json``."""
        d = self.camera.to_dict()
        d.update({"errors": flatten_errors(self.errors), "std": dict(self.std), "sigma_px": self.sigma_px,
                  "source_detector_mm": self.camera.source_detector_mm,
                  "linear": self.camera_linear.to_dict(), "outliers": list(self.outliers),
                  "warnings": list(self.warnings), "condition": self.condition, "n_points": self.n_points,
                  "input_hash": self.input_hash})
        return d


def _normalise_1d(u: np.ndarray) -> np.ndarray:
    m = u.mean()
    sc = np.mean(np.abs(u - m))
    sc = 1.0 / sc if sc > 0 else 1.0
    return np.array([[sc, -sc * m], [0.0, 1.0]])


def _normalise_2d(xy: np.ndarray) -> np.ndarray:
    m = xy.mean(axis=0)
    d = np.mean(np.hypot(*(xy - m).T))
    sc = math.sqrt(2.0) / d
    return np.array([[sc, 0.0, -sc * m[0]], [0.0, sc, -sc * m[1]], [0.0, 0.0, 1.0]])


def _params_from_h(H: np.ndarray, pixel_mm: float) -> LineScanCamera:
    """Eq. 4.28-4.32 for an H already scaled by lambda = 1/sqrt(h4^2 + h5^2) (sign fixed)."""
    h1, h2, h3 = H[0]
    h4, h5, h6 = H[1]
    theta = math.atan2(-h4, h5)                          # eq. 4.28
    ty = h6                                              # eq. 4.29
    u0 = h1 * h4 + h2 * h5                               # eq. 4.30
    c, s = math.cos(theta), math.sin(theta)
    # eq. 4.31 is f' = -(h1 - u0 h4) / h5; the projection on (cos, sin) below is the
    # same number and does not divide by cos(theta)
    f = -(h1 * c + h2 * s)
    if f == 0:
        raise CalibrationError("the homography gives f' = 0: the points do not determine the X-ray camera")
    tx = -(h3 - u0 * ty) / f                             # eq. 4.32
    return LineScanCamera(f=f, u0=u0, theta=theta, tx=tx, ty=ty, pixel_mm=pixel_mm)


def calibrate_linescan(xy, u, *, pixel_mm: float = 0.4, max_nfev: int = 2000,
                       degenerate_rel_std: float = 0.1) -> LineScanCalibration:
    """Calibrate the X-ray line-scan camera from steel-pin correspondences (section 4.3).

    Hartley-normalised DLT for the 2 x 3 homography H (eq. 4.25-4.26), sign
    of H chosen so every pin lies in front of the source
    (``s = -sin(theta) Xw + cos(theta) Yw + ty > 0``), parameters from eq.
    4.28-4.32, then Levenberg-Marquardt on the detector-pixel error (eq.
    4.24) with the analytic Jacobian, and the covariance scaled by the
    residual variance.

    Parameters
    ----------
    xy : array_like, shape (N, 2)
        Pin positions (Xw, Yw) in the beam plane, mm; N >= 6, not all at one
        height (one height gives a degenerate 1-D problem).
    u : array_like, shape (N,)
        Their detector coordinates u', pixels.
    pixel_mm : float, default 0.4
        Detector pitch, mm (for mm errors and the source-detector distance).
    max_nfev : int
        LM evaluation budget.
    degenerate_rel_std : float, default 0.1
        A warning calls the pin layout near-degenerate when the standard
        deviation of f' exceeds this fraction of |f'| (pins over too small a
        height range: f' and the depth cannot be separated).

    Returns
    -------
    LineScanCalibration

    Raises
    ------
    CalibrationError
        Fewer than 6 points, all points at one height or on one line,
        points on both sides of the source, or a singular DLT.
    ValueError
        NaN/inf, wrong shapes, mismatched lengths.

    References
    ----------
    Hartley 1997, doi:10.1109/34.601246 (normalisation); Hartley and
    Zisserman 2004, algorithm 4.2 (normalised DLT),
    doi:10.1017/CBO9780511811685; *Machine Vision Technology for Food Quality and Safety Inspections* (dissertation),
    4.3.2-4.3.3.
    """
    P = as_float_array(xy, "xy", shape=(None, 2))
    uu = as_float_array(u, "u", ndim=1)
    n = check_same_length(xy=P, u=uu)
    pixel_mm = check_positive(pixel_mm, "pixel_mm")
    degenerate_rel_std = check_positive(degenerate_rel_std, "degenerate_rel_std")
    if n < 6:
        raise CalibrationError(f"xy: the X-ray camera calibration needs at least 6 pins, got {n}; give at least 6 "
                               "pins spread across the beam and over two or more heights")
    yscale = max(float(np.ptp(P[:, 0])), 1.0)
    if np.ptp(P[:, 1]) <= 1e-9 * yscale:
        raise CalibrationError(f"xy: all {n} pins are at one height (Yw = {P[0, 1]:g} mm); the X-ray camera "
                               "cannot be calibrated from one height: use pins at two or more heights")
    c = P - P.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[-1] / sv[0] < 1e-6:
        raise CalibrationError("xy: all pins lie on one line; use pins spread over at least two heights")
    warns: list[str] = []
    # normalised DLT, eq. 4.25-4.26
    Tw = _normalise_2d(P)
    Tu = _normalise_1d(uu)
    Pn = np.column_stack([P, np.ones(n)]) @ Tw.T
    un = Tu[0, 0] * uu + Tu[0, 1]
    V = np.column_stack([Pn, -un[:, None] * Pn])
    _, svV, Vt = np.linalg.svd(V)
    if svV[-2] <= 1e-12 * svV[0]:
        raise CalibrationError("the DLT system (eq. 4.26) has more than one null vector: the pins do not "
                               "determine H; spread them over the field of view and over heights")
    Hn = Vt[-1].reshape(2, 3)
    H = np.linalg.solve(Tu, Hn) @ Tw
    lam = 1.0 / math.hypot(H[1, 0], H[1, 1])
    H = H * lam
    s = np.column_stack([P, np.ones(n)]) @ H[1]
    if np.all(s < 0):
        H = -H
        s = -s
    elif not np.all(s > 0):
        raise CalibrationError(f"the pins lie on both sides of the source ({int((s > 0).sum())} in front, "
                               f"{int((s <= 0).sum())} behind) for the DLT homography: check the correspondences")
    cam_lin = _params_from_h(H, pixel_mm)

    def fun(p, jac=False):
        if p[0] == 0:
            return invalid_residuals(n, 5, jac)
        uh, J, _ = LineScanCamera.from_params(p, pixel_mm).project_jacobian(P)
        r, J = guard_nonfinite(uh - uu, J)
        return (r, J) if jac else r

    res = solve_lm(fun, cam_lin.params, max_nfev)
    if stopped_early(res):
        warns.append(f"LM refinement stopped without converging: {res.message}")
    cam = LineScanCamera.from_params(res.x, pixel_mm)
    r, J = fun(cam.params, True)
    if not np.all(np.isfinite(cam.project(P))):
        raise CalibrationError("the refined X-ray camera does not see every pin in front of the source")
    cov, sigma2, cond = covariance_from_jacobian(J, r)
    # focal spot covariance through its analytic Jacobian w.r.t. (theta, tx, ty)
    ct, st = math.cos(cam.theta), math.sin(cam.theta)
    # S = -R^T t = -(c tx - s ty, s tx + c ty)
    Js = np.zeros((2, 5))
    Js[0, 2] = -(-st * cam.tx - ct * cam.ty)
    Js[1, 2] = -(ct * cam.tx - st * cam.ty)
    Js[0, 3], Js[0, 4] = -ct, st
    Js[1, 3], Js[1, 4] = -st, -ct
    cov_s = Js @ cov @ Js.T
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    std = {k: float(v) for k, v in zip(LINESCAN_PARAM_NAMES, sd)}
    std["source_x"], std["source_y"] = (float(v) for v in np.sqrt(np.clip(np.diag(cov_s), 0, None)))
    dist = np.abs(r)
    errors = error_statistics(dist, pixel_mm)
    if cam.f < 0:
        warns.append("f' < 0: the detector index grows toward +x (+X_w for small theta), the mounting opposite "
                     "to the text's; the model keeps the sign")
    if cond > 1e10:
        warns.append(f"the Jacobian is ill-conditioned (condition {cond:.2e}): the pins do not determine every "
                     "parameter; add pins at other heights")
    rel_f = std["f"] / abs(cam.f)
    if rel_f > degenerate_rel_std:
        warns.append(f"near-degenerate pin layout: f' is determined only to {100 * rel_f:.0f} % (std {std['f']:.3g} "
                     f"px); the pins span {np.ptp(P[:, 1]):.3g} mm in height -- spread them over a larger height "
                     "range (and across the beam)")
    if n < 8:
        warns.append(f"only {n} pins for 5 parameters: the uncertainty rests on {n - 5} degrees of freedom")
    outliers, _ = find_outliers(dist, 1)
    if outliers:
        warns.append(f"{len(outliers)} pin(s) beyond 3 robust sigmas: {outliers[:10]}")
    for w in warns:
        warnings.warn(w, CalibrationWarning, stacklevel=2)
    logger.info("line-scan calibration: %d pins, RMS %.4f px, condition %.3g", n, errors["px"]["rms"], cond)
    return LineScanCalibration(
        camera=cam, camera_linear=cam_lin, H_dlt=H, std=std, covariance=cov, correlation=corr, errors=errors,
        residuals_px=r, sigma_px=float(math.sqrt(sigma2)), outliers=outliers, warnings=warns, condition=cond,
        input_hash=input_hash(P, uu, extra=f"{pixel_mm}"))
