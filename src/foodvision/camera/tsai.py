"""Tsai's camera model (one radial distortion term) and its coplanar calibration.

Model (dissertation eq. 4.4-4.7; Tsai 1987; Willson's Tsai-method v3.0b3)::

    (Xc, Yc, Zc) = R (Xw, Yw, Zw) + T                    world mm -> camera mm
    (xu, yu)     = f (Xc, Yc) / Zc                        undistorted sensor mm
    (xu, yu)     = (1 + kappa1 rd^2) (xd, yd)             rd^2 = xd^2 + yd^2
    col = sx xd / dpx + Cx,   row = yd / dpy + Cy         pixels (col, row)

with ``dpx = dx Ncx / Nfx`` and ``dpy = dy``.  ``R`` is ``R_cam_world``
(Tsai's convention, ``R = Rz(rz) Ry(ry) Rx(rx)``), ``T`` is ``t_cam_world``
in mm, pixels follow ``docs/conventions.md`` (origin at the centre of the
top-left pixel, row down).

References
----------
R. Y. Tsai, "A versatile camera calibration technique for high-accuracy 3D
machine vision metrology using off-the-shelf TV cameras and lenses", IEEE J.
Robotics and Automation 3(4), 323-344, 1987. doi:10.1109/JRA.1987.1087109
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from foodvision._validation import as_float_array, check_positive, check_same_length
from foodvision.camera import _kernels as K
from foodvision.camera.stats import (covariance_from_jacobian, error_statistics, find_outliers, flatten_errors,
                                    input_hash)

__all__ = ["SensorConstants", "TsaiCamera", "TsaiCalibration", "calibrate_tsai", "TSAI_PARAM_NAMES",
           "CalibrationError"]

#: order of the parameter vector used by :meth:`TsaiCamera.project_jacobian`,
#: the covariance matrix and the ``std`` dictionaries.
TSAI_PARAM_NAMES = ("f", "kappa1", "Rx", "Ry", "Rz", "Tx", "Ty", "Tz", "cx", "cy")


class CalibrationError(ValueError):
    """A calibration cannot be computed from the given data (degenerate or bad input)."""


# ============================================================================= sensor


@dataclass(frozen=True)
class SensorConstants:
    """Tsai's sensor constants of a CCD camera.

    Parameters
    ----------
    dx, dy : float
        Centre-to-centre distance of sensor elements in x (scan line) and y,
        mm (7.4e-3 for the Pulnix TM-6740CL; 0.023 for Willson's sample data).
    ncx : float
        Number of sensor elements in x (Tsai's Ncx).
    nfx : float
        Number of pixels in a frame-grabber line (Tsai's Nfx).
    sx : float, default 1.0
        Horizontal scale factor.  Not observable from one coplanar view, so it
        stays fixed at the given value.

    Attributes
    ----------
    dpx : float
        Effective pixel width ``dx * ncx / nfx``, mm.
    dpy : float
        Effective pixel height ``dy``, mm.
    """

    dx: float
    dy: float
    ncx: float
    nfx: float
    sx: float = 1.0

    def __post_init__(self) -> None:
        for name in ("dx", "dy", "ncx", "nfx", "sx"):
            object.__setattr__(self, name, check_positive(getattr(self, name), name))

    @property
    def dpx(self) -> float:
        return self.dx * self.ncx / self.nfx

    @property
    def dpy(self) -> float:
        return self.dy

    def to_dict(self) -> dict[str, float]:
        return {"dx": self.dx, "dy": self.dy, "ncx": self.ncx, "nfx": self.nfx, "sx": self.sx}


# ============================================================================= camera


def _as_rotation(R: Any) -> np.ndarray:
    R = as_float_array(R, "R", shape=(3, 3))
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError(f"R must be a rotation matrix (orthonormal, det +1), got |R R^T - I| = {err:.2e} "
                         f"and det = {np.linalg.det(R):.6f}; build it with TsaiCamera.from_euler or "
                         "orthonormalise it first")
    return K.nearest_rotation(R)


@dataclass(frozen=True, eq=False)
class TsaiCamera:
    """A calibrated (or true) CCD camera in Tsai's model.

    Parameters
    ----------
    sensor : SensorConstants
        dx, dy, Ncx, Nfx, sx.
    f : float
        Effective focal length, mm (> 0).
    kappa1 : float
        Radial distortion, 1/mm^2 (sensor plane, distorted radius).
    R : array_like, shape (3, 3)
        ``R_cam_world`` (Tsai's R), a rotation.
    T : array_like, shape (3,)
        ``t_cam_world``, mm.
    cx, cy : float
        Principal point (Tsai's Cx, Cy), pixels.

    Notes
    -----
    Frames and pixel origin: ``docs/conventions.md``.  Every method takes and
    returns float64 arrays; a point that cannot be imaged (behind the camera,
    or beyond the fold radius of a barrel distortion) gives NaN, never a wrong
    number.
    """

    sensor: SensorConstants
    f: float
    kappa1: float
    R: np.ndarray
    T: np.ndarray
    cx: float
    cy: float
    _euler: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.sensor, SensorConstants):
            raise TypeError(f"sensor must be a SensorConstants, got {type(self.sensor).__name__}")
        object.__setattr__(self, "f", check_positive(self.f, "f"))
        k = float(self.kappa1)
        if not math.isfinite(k):
            raise ValueError(f"kappa1 must be finite, got {self.kappa1!r}")
        object.__setattr__(self, "kappa1", k)
        R = _as_rotation(self.R)
        T = as_float_array(self.T, "T", shape=(3,)).copy()
        R.setflags(write=False)
        T.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "T", T)
        for name in ("cx", "cy"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "_euler", K.matrix_to_euler(R))

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_euler(cls, sensor: SensorConstants, f: float, kappa1: float, rx: float, ry: float, rz: float,
                   T, cx: float, cy: float) -> "TsaiCamera":
        """Build from Tsai's Euler angles (radians), ``R = Rz(rz) Ry(ry) Rx(rx)``."""
        return cls(sensor, f, kappa1, K.euler_to_matrix(rx, ry, rz), T, cx, cy)

    @classmethod
    def from_params(cls, sensor: SensorConstants, params) -> "TsaiCamera":
        """Build from a parameter vector ordered as :data:`TSAI_PARAM_NAMES`."""
        p = np.asarray(params, dtype=np.float64)
        return cls.from_euler(sensor, p[0], p[1], p[2], p[3], p[4], p[5:8], p[8], p[9])

    @classmethod
    def look_at(cls, sensor: SensorConstants, f: float, kappa1: float, eye, target, up, cx: float,
                cy: float) -> "TsaiCamera":
        """A camera at ``eye`` (world mm) whose optical axis passes through ``target``.

        ``up`` is a world direction that appears pointing up in the image (the
        camera's -y axis is the component of ``up`` orthogonal to the axis).
        Useful to place a camera of the rig twin.
        """
        eye = as_float_array(eye, "eye", shape=(3,))
        target = as_float_array(target, "target", shape=(3,))
        up = as_float_array(up, "up", shape=(3,))
        z = target - eye
        if np.linalg.norm(z) == 0:
            raise ValueError("target must differ from eye")
        z /= np.linalg.norm(z)
        y = -(up - (up @ z) * z)
        if np.linalg.norm(y) < 1e-9:
            raise ValueError("up must not be parallel to the viewing direction target - eye")
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        R = np.stack([x, y, z])
        return cls(sensor, f, kappa1, R, -R @ eye, cx, cy)

    # ----------------------------------------------------------------- properties
    @property
    def euler(self) -> tuple[float, float, float]:
        """(Rx, Ry, Rz) Tsai Euler angles of ``R``, radians."""
        return self._euler

    @property
    def params(self) -> np.ndarray:
        """Parameter vector ordered as :data:`TSAI_PARAM_NAMES`."""
        rx, ry, rz = self._euler
        return np.array([self.f, self.kappa1, rx, ry, rz, *self.T, self.cx, self.cy])

    @property
    def center_world(self) -> np.ndarray:
        """Optical centre in world coordinates, ``-R^T T`` (mm)."""
        return -self.R.T @ self.T

    # ----------------------------------------------------------------- sensor <-> pixel
    def _pixels_to_sensor(self, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self.sensor
        return s.dpx * (px[:, 0] - self.cx) / s.sx, s.dpy * (px[:, 1] - self.cy)

    def _sensor_to_pixels(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        s = self.sensor
        return np.stack([s.sx * x / s.dpx + self.cx, y / s.dpy + self.cy], axis=-1)

    def distort(self, xy_undistorted_mm) -> np.ndarray:
        """Undistorted -> distorted sensor coordinates (inverse of eq. 4.6), mm.

        Parameters
        ----------
        xy_undistorted_mm : array_like, shape (N, 2)

        Returns
        -------
        ndarray, shape (N, 2)
            NaN where no distorted point maps to the input (beyond the fold of
            a barrel distortion, kappa1 < 0).
        """
        p = as_float_array(xy_undistorted_mm, "xy_undistorted_mm", shape=(None, 2))
        return np.stack(K.distort_sensor(p[:, 0], p[:, 1], self.kappa1), axis=-1)

    def undistort(self, xy_distorted_mm) -> np.ndarray:
        """Distorted -> undistorted sensor coordinates (eq. 4.6), mm, shape (N, 2)."""
        p = as_float_array(xy_distorted_mm, "xy_distorted_mm", shape=(None, 2))
        return np.stack(K.undistort_sensor(p[:, 0], p[:, 1], self.kappa1), axis=-1)

    def undistort_pixels(self, pixels) -> np.ndarray:
        """Pixels -> the pixels an ideal (distortion-free) camera would see, (N, 2)."""
        px = as_float_array(pixels, "pixels", shape=(None, 2))
        xu, yu = K.undistort_sensor(*self._pixels_to_sensor(px), self.kappa1)
        return self._sensor_to_pixels(xu, yu)

    def distort_pixels(self, pixels_undistorted) -> np.ndarray:
        """Inverse of :meth:`undistort_pixels` (Newton on the cubic), (N, 2); NaN beyond the fold."""
        px = as_float_array(pixels_undistorted, "pixels_undistorted", shape=(None, 2))
        xd, yd = K.distort_sensor(*self._pixels_to_sensor(px), self.kappa1)
        return self._sensor_to_pixels(xd, yd)

    # ----------------------------------------------------------------- projection
    def to_camera(self, points_world) -> np.ndarray:
        """World mm -> camera mm (eq. 4.4), (N, 3)."""
        P = as_float_array(points_world, "points_world", shape=(None, 3))
        return P @ self.R.T + self.T

    def project(self, points_world) -> np.ndarray:
        """Project world points to distorted pixels (eq. 4.4-4.7).

        Parameters
        ----------
        points_world : array_like, shape (N, 3)
            World points, mm.

        Returns
        -------
        ndarray, shape (N, 2)
            (col, row) pixels; NaN for points on or behind the camera plane
            (Zc <= 0) or beyond the distortion fold.
        """
        Pc = self.to_camera(points_world)
        with np.errstate(invalid="ignore", divide="ignore"):
            zc = np.where(Pc[:, 2] > 0, Pc[:, 2], np.nan)
            xu = self.f * Pc[:, 0] / zc
            yu = self.f * Pc[:, 1] / zc
        xd, yd = K.distort_sensor(xu, yu, self.kappa1)
        return self._sensor_to_pixels(xd, yd)

    def project_jacobian(self, points_world) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Projection and its analytic Jacobians.

        Parameters
        ----------
        points_world : array_like, shape (N, 3)

        Returns
        -------
        pixels : ndarray, shape (N, 2)
        J_params : ndarray, shape (N, 2, 10)
            d(col, row) / d(params), parameters ordered as
            :data:`TSAI_PARAM_NAMES` (f, kappa1, Rx, Ry, Rz, Tx, Ty, Tz, cx, cy).
        J_points : ndarray, shape (N, 2, 3)
            d(col, row) / d(Xw, Yw, Zw).

        Notes
        -----
        The distortion inverse is differentiated implicitly:
        ``xu = xd (1 + k |xd|^2)`` gives ``A d(xd) = d(xu) - xd |xd|^2 dk``
        with ``A = (1 + k r^2) I + 2 k xd xd^T``.
        """
        P = as_float_array(points_world, "points_world", shape=(None, 3))
        n = P.shape[0]
        Pc = P @ self.R.T + self.T
        with np.errstate(invalid="ignore", divide="ignore"):
            zc = np.where(Pc[:, 2] > 0, Pc[:, 2], np.nan)
            a, b = Pc[:, 0] / zc, Pc[:, 1] / zc
        xu, yu = self.f * a, self.f * b
        xd, yd = K.distort_sensor(xu, yu, self.kappa1)
        pixels = self._sensor_to_pixels(xd, yd)
        Ainv, dk = K.distort_jacobians(xd, yd, self.kappa1)
        s = self.sensor
        S = np.array([s.sx / s.dpx, 1.0 / s.dpy])  # d(pixel)/d(xd, yd)
        # d(xu, yu)/d(Pc): (N, 2, 3)
        dU_dPc = np.zeros((n, 2, 3))
        fz = self.f / zc
        dU_dPc[:, 0, 0] = fz
        dU_dPc[:, 0, 2] = -fz * a
        dU_dPc[:, 1, 1] = fz
        dU_dPc[:, 1, 2] = -fz * b
        dD_dPc = np.einsum("nij,njk->nik", Ainv, dU_dPc)  # d(xd,yd)/dPc
        dpix_dPc = S[None, :, None] * dD_dPc
        J = np.zeros((n, 2, 10))
        J[:, :, 0] = S[None] * np.einsum("nij,nj->ni", Ainv, np.stack([a, b], axis=-1))
        J[:, :, 1] = S[None] * dk
        dRs = K.euler_derivatives(*self._euler)
        for i, dR in enumerate(dRs):
            J[:, :, 2 + i] = np.einsum("nik,nk->ni", dpix_dPc, P @ dR.T)
        J[:, :, 5:8] = dpix_dPc
        J[:, 0, 8] = 1.0
        J[:, 1, 9] = 1.0
        J_points = np.einsum("nik,kj->nij", dpix_dPc, self.R)
        return pixels, J, J_points

    # ----------------------------------------------------------------- back-projection
    def _ray_directions_camera(self, px: np.ndarray) -> np.ndarray:
        """Undistorted viewing directions (xu, yu, f) of (N, 2) pixels, camera frame, mm (not unit)."""
        xu, yu = K.undistort_sensor(*self._pixels_to_sensor(px), self.kappa1)
        return np.stack([xu, yu, np.full_like(xu, self.f)], axis=-1)

    def unproject_to_plane(self, pixels) -> np.ndarray:
        """Back-project pixels onto the world plane Zw = 0 (the laser plane).

        Undistortion (eq. 4.6) then the ray-plane intersection, i.e. the plane
        homography of section 4.4.

        Parameters
        ----------
        pixels : array_like, shape (N, 2)
            (col, row) distorted pixels.

        Returns
        -------
        ndarray, shape (N, 2)
            (Xw, Yw) in mm; NaN where the ray is parallel to the plane or
            meets it behind the camera.
        """
        px = as_float_array(pixels, "pixels", shape=(None, 2), finite=False)
        d = self._ray_directions_camera(px)
        r3 = self.R[:, 2]  # world z axis in camera coordinates
        num = r3 @ self.T
        den = d @ r3
        with np.errstate(invalid="ignore", divide="ignore"):
            lam = num / den
        lam = np.where(np.isfinite(lam) & (lam > 0), lam, np.nan)
        Pw = (lam[:, None] * d - self.T) @ self.R  # R^T (lam d - T)
        return Pw[:, :2]

    def rays_world(self, pixels) -> tuple[np.ndarray, np.ndarray]:
        """Viewing rays of pixels in world coordinates.

        Parameters
        ----------
        pixels : array_like, shape (N, 2)
            (col, row) distorted pixels.

        Returns
        -------
        origin : ndarray, shape (3,)
            The optical centre ``-R^T T`` (mm).
        directions : ndarray, shape (N, 3)
            Unit directions; ``origin + lam * d`` (lam > 0) projects to the pixel.
        """
        px = as_float_array(pixels, "pixels", shape=(None, 2))
        d = self._ray_directions_camera(px) @ self.R  # R^T d
        return self.center_world, d / np.linalg.norm(d, axis=1, keepdims=True)

    def mm_per_pixel_on_plane(self, pixels) -> np.ndarray:
        """Local resolution on the plane Zw = 0 at the given pixels, mm/pixel.

        ``1 / sqrt(|det J|)`` with ``J`` the analytic 2 x 2 Jacobian of the
        projection w.r.t. (Xw, Yw) at the back-projected point: the side of
        the square of the plane that one pixel covers (geometric mean of the
        two directions).  Used to turn pixel errors into mm (tables 4.1, 4.3).

        Parameters
        ----------
        pixels : array_like, shape (N, 2)

        Returns
        -------
        ndarray, shape (N,)
        """
        xy = self.unproject_to_plane(pixels)
        P = np.column_stack([xy, np.zeros(len(xy))])
        ok = np.isfinite(P).all(axis=1)
        out = np.full(len(xy), np.nan)
        if ok.any():
            _, _, Jp = self.project_jacobian(P[ok])
            det = Jp[:, 0, 0] * Jp[:, 1, 1] - Jp[:, 0, 1] * Jp[:, 1, 0]
            out[ok] = 1.0 / np.sqrt(np.abs(det))
        return out

    # ----------------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict with the keys of ``calib tsai --json``.

        ``f`` (mm), ``kappa1`` (1/mm^2), ``R`` (3 x 3), ``T`` (mm), ``cx``,
        ``cy`` (px), ``sx``, ``ncx``, ``nfx``, ``dx``, ``dy`` (mm) and, for
        reading convenience, ``Rx``, ``Ry``, ``Rz`` (radians; ignored on load).
        """
        rx, ry, rz = self._euler
        return {"f": self.f, "kappa1": self.kappa1, "R": self.R.tolist(), "T": self.T.tolist(),
                "cx": self.cx, "cy": self.cy, **self.sensor.to_dict(), "Rx": rx, "Ry": ry, "Rz": rz}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TsaiCamera":
        """Inverse of :meth:`to_dict`; a missing key raises ``KeyError`` naming it."""
        missing = [k for k in ("f", "kappa1", "R", "T", "cx", "cy", "ncx", "nfx", "dx", "dy") if k not in d]
        if missing:
            raise KeyError(f"Tsai camera dict lacks key(s) {missing}; expected the keys of TsaiCamera.to_dict()")
        sensor = SensorConstants(dx=d["dx"], dy=d["dy"], ncx=d["ncx"], nfx=d["nfx"], sx=d.get("sx", 1.0))
        return cls(sensor, d["f"], d["kappa1"], d["R"], d["T"], d["cx"], d["cy"])

    def __repr__(self) -> str:
        rx, ry, rz = np.degrees(self._euler)
        return (f"TsaiCamera(f={self.f:.4f} mm, kappa1={self.kappa1:.4e}, R=euler({rx:.3f}, {ry:.3f}, {rz:.3f}) deg, "
                f"T={np.round(self.T, 3).tolist()} mm, cx={self.cx:.3f}, cy={self.cy:.3f}, sensor={self.sensor})")


# ============================================================================= calibration


def _check_not_collinear(xy: np.ndarray, name: str, what: str) -> None:
    c = xy - xy.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[0] == 0 or sv[-1] / sv[0] < 1e-6:
        raise CalibrationError(f"{name}: the {what} are collinear (singular values {sv[0]:.3g}, {sv[-1]:.3g}); "
                               "coplanar calibration needs points spread over the plane, not along one line")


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
        })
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


_BIG = 1e6


def _pixel_residuals(p: np.ndarray, P: np.ndarray, px: np.ndarray, sensor: SensorConstants, jac: bool = False):
    try:
        cam = TsaiCamera.from_params(sensor, p)
    except ValueError:  # e.g. f <= 0 during an excursion of the optimiser
        r = np.full(2 * len(P), _BIG)
        return (r, np.zeros((2 * len(P), 10))) if jac else r
    proj, J, _ = cam.project_jacobian(P)
    r = (proj - px).ravel()
    J = J.reshape(2 * len(P), 10)
    bad = ~np.isfinite(r)
    if bad.any():
        r[bad] = _BIG
        J[bad] = 0.0
    J[~np.isfinite(J)] = 0.0
    return (r, J) if jac else r


def _lsq(fun, x0, max_nfev):
    res = least_squares(lambda x: fun(x, jac=False), x0, jac=lambda x: fun(x, jac=True)[1],
                        method="lm", x_scale="jac", max_nfev=max_nfev, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return res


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
                   degenerate_tilt_deg: float = 5.0) -> TsaiCalibration:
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

    Returns
    -------
    TsaiCalibration

    Raises
    ------
    CalibrationError
        Fewer than 5 points, collinear points, points off Zw = 0, a singular
        linear system, or no solution imaging every point.
    ValueError
        NaN/inf, wrong shapes, mismatched lengths, unknown objective.

    References
    ----------
    R. Y. Tsai, IEEE J. Robotics and Automation 3(4), 1987,
    doi:10.1109/JRA.1987.1087109 (appendix); Chen, dissertation, 4.2.2.
    """
    if objective not in ("pixel", "tsai"):
        raise ValueError(f"objective must be 'pixel' or 'tsai', got {objective!r}")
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
    T = np.array([Tx, Ty, Tz])
    steps["step5"] = {"f": f, "Tz": Tz, "R": R.tolist()}

    # (6) LM on f, Tz, kappa1 (eq. 4.19)
    rx, ry, rz = K.matrix_to_euler(R)
    base = np.array([f, 0.0, rx, ry, rz, Tx, Ty, Tz, cx0, cy0])
    sub = [0, 7, 1]

    def fun6(q, jac=False):
        p = base.copy()
        p[sub] = q
        out = _tsai_residuals(p, P, px, sensor, jac=jac)
        return (out[0], out[1][:, sub]) if jac else out

    lm6 = _lsq(fun6, np.array([f, Tz, 0.0]), max_nfev)
    p6 = base.copy()
    p6[sub] = lm6.x
    steps["step6"] = {"f": float(p6[0]), "Tz": float(p6[7]), "kappa1": float(p6[1])}

    # (7) full LM on f, R, T, kappa1, Cx, Cy (eq. 4.20)
    lm7 = _lsq(lambda x, jac=False: _tsai_residuals(x, P, px, sensor, jac=jac), p6, max_nfev)
    p7 = lm7.x
    if p7[0] <= 0:
        raise CalibrationError("the eq. 4.20 refinement ended at f <= 0; the data do not fit the model")
    cam_tsai = TsaiCamera.from_params(sensor, p7)

    # (8) LM on the pixel re-projection error
    lm8 = _lsq(lambda x, jac=False: _pixel_residuals(x, P, px, sensor, jac=jac), p7, max_nfev)
    cam_pix = TsaiCamera.from_params(sensor, lm8.x)

    stats_t = _pixel_stats(cam_tsai, P, px)[0]
    stats_p = _pixel_stats(cam_pix, P, px)[0]
    if stats_p["px"]["rms"] > stats_t["px"]["rms"] * (1 + 1e-9):
        warns.append("the pixel refinement did not lower the pixel error below the eq. 4.20 solution; "
                     "kept its result anyway (check for outliers)")
    cam = cam_pix if objective == "pixel" else cam_tsai
    p_final = cam.params
    if objective == "pixel":
        r, J = _pixel_residuals(p_final, P, px, sensor, jac=True)
    else:
        r, J = _tsai_residuals(p_final, P, px, sensor, jac=True)
    cov, sigma2, cond = covariance_from_jacobian(J, r)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    std = {name: float(v) for name, v in zip(TSAI_PARAM_NAMES, sd)}
    errors, res_px, dist = _pixel_stats(cam, P, px)
    sigma_px = float(math.sqrt(float(res_px.ravel() @ res_px.ravel()) / max(2 * n - 10, 1)))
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
        warns.append(f"only {n} points for 10 parameters: the uncertainty estimate rests on {2 * n - 10} degrees "
                     "of freedom")
    outliers, _ = find_outliers(dist, 2)
    if outliers:
        warns.append(f"{len(outliers)} point(s) beyond 3 robust sigmas: {outliers[:10]}")
    for name, rr in (("step6", lm6), ("step7", lm7), ("pixel", lm8)):
        if _status_failed(rr):
            warns.append(f"LM stage {name} stopped without converging: {rr.message}")
    alternatives = {"tsai": {"camera": cam_tsai.to_dict(), "errors": stats_t},
                    "pixel": {"camera": cam_pix.to_dict(), "errors": stats_p}}
    return TsaiCalibration(
        camera=cam, objective=objective, std=std, covariance=cov, correlation=corr, errors=errors,
        errors_tsai_objective=errors_tsai, residuals_px=res_px, distances_px=dist, sigma_px=sigma_px,
        outliers=outliers, warnings=warns, alternatives=alternatives, steps=steps, condition=cond,
        input_hash=input_hash(P, px, extra=f"{sensor.to_dict()}|{cx0}|{cy0}|{objective}"))


def _status_failed(res) -> bool:
    """True when a scipy least_squares result ran out of evaluations."""
    return int(res.status) == 0
