"""Tsai's camera model (one radial distortion term): project, unproject, analytic Jacobians.

Model (dissertation eq. 4.4-4.7; Tsai 1987; Willson's Tsai-method v3.0b3)::

    (Xc, Yc, Zc) = R (Xw, Yw, Zw) + T                    world mm -> camera mm
    (xu, yu)     = f (Xc, Yc) / Zc                        undistorted sensor mm
    (xu, yu)     = (1 + kappa1 rd^2) (xd, yd)             rd^2 = xd^2 + yd^2
    col = sx xd / dpx + Cx,   row = yd / dpy + Cy         pixels (col, row)

with ``dpx = dx Ncx / Nfx`` and ``dpy = dy``.  ``R`` is ``R_cam_world``
(Tsai's convention, ``R = Rz(rz) Ry(ry) Rx(rx)``), ``T`` is ``t_cam_world``
in mm, pixels follow ``docs/conventions.md`` (origin at the centre of the
top-left pixel, row down).  The calibration that estimates this model is
:mod:`foodvision.camera.tsai_calibration`.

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

from foodvision._validation import as_float_array, check_positive
from foodvision.camera import _kernels as K

__all__ = ["SensorConstants", "TsaiCamera", "TSAI_PARAM_NAMES"]

#: order of the parameter vector used by :meth:`TsaiCamera.project_jacobian`,
#: the covariance matrix and the ``std`` dictionaries.
TSAI_PARAM_NAMES = ("f", "kappa1", "Rx", "Ry", "Rz", "Tx", "Ty", "Tz", "cx", "cy")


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


#: A matrix this close to orthonormal (max |R R^T - I|, a few float64 ulps) is kept bit for bit: re-projecting
#: it onto the rotations (an SVD, whose last bits depend on the LAPACK build and the CPU) would change nothing
#: but those bits, and a camera read back from its JSON file would then differ from the one written.
_ROTATION_EXACT = 1e-14


def _as_rotation(R: Any) -> np.ndarray:
    R = as_float_array(R, "R", shape=(3, 3))
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError(f"R must be a rotation matrix (orthonormal, det +1), got |R R^T - I| = {err:.2e} "
                         f"and det = {np.linalg.det(R):.6f}; build it with TsaiCamera.from_euler or "
                         "orthonormalise it first")
    if err <= _ROTATION_EXACT:
        return R.copy()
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
                   T, cx: float, cy: float) -> TsaiCamera:
        """Build from Tsai's Euler angles (radians), ``R = Rz(rz) Ry(ry) Rx(rx)``."""
        return cls(sensor, f, kappa1, K.euler_to_matrix(rx, ry, rz), T, cx, cy)

    @classmethod
    def from_params(cls, sensor: SensorConstants, params) -> TsaiCamera:
        """Build from a parameter vector ordered as :data:`TSAI_PARAM_NAMES`."""
        p = np.asarray(params, dtype=np.float64)
        return cls.from_euler(sensor, p[0], p[1], p[2], p[3], p[4], p[5:8], p[8], p[9])

    @classmethod
    def look_at(cls, sensor: SensorConstants, f: float, kappa1: float, eye, target, up, cx: float,
                cy: float) -> TsaiCamera:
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
    def from_dict(cls, d: dict[str, Any]) -> TsaiCamera:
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
