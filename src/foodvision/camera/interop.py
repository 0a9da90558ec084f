"""Calibrations in the formats of other tools: OpenCV, ROS ``camera_info``, HALCON; and back from OpenCV.

Tsai's radial model is not OpenCV's (nor HALCON's): Tsai maps *distorted*
sensor coordinates to undistorted ones, ``xu = xd (1 + kappa1 rd^2)``; OpenCV's
plumb-bob model maps undistorted normalised coordinates to distorted ones,
``x'' = x' (1 + k1 r^2 + k2 r^4 + k3 r^6) + tangential``; HALCON's division
model maps distorted to undistorted as ``u = u~ / (1 + kappa r~^2)``.  So the
other tool's coefficients are *fitted* to the Tsai mapping over the whole
image (a grid of pixels covering the frame), and the fit error -- the
largest and the RMS pixel distance between the two mappings on that grid --
is written beside them.  The pinhole part maps exactly:

    fx = f sx / dpx,  fy = f / dpy,  (cx, cy) the same pixels,
    OpenCV rvec = Rodrigues(R_cam_world), tvec = t_cam_world (mm).

Pixels are (col, row) with the origin at the centre of the top-left pixel
in foodvision, OpenCV and HALCON alike, so no half-pixel shift is needed.
The formats and the X-ray line-scan camera's own format: ``docs/camera.md``.

References
----------
OpenCV camera calibration and 3D reconstruction (``calib3d``), the pinhole
model with ``k1, k2, p1, p2, k3``: https://docs.opencv.org/ .
ROS ``sensor_msgs/CameraInfo`` and the ``camera_calibration_parsers`` YAML.
MVTec HALCON, ``write_cam_par`` / ``write_pose`` (area-scan division model,
pose type 0: ``R = Rx(alpha) Ry(beta) Rz(gamma)``, translation in metres).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from foodvision._validation import as_float_array, check_positive
from foodvision.camera.linescan import LineScanCamera
from foodvision.camera.tsai_model import SensorConstants, TsaiCamera

__all__ = ["OpenCVIntrinsics", "opencv_intrinsics", "opencv_yaml", "ros_camera_info_yaml", "halcon_division",
           "halcon_cam_par_text", "halcon_pose_text", "linescan_description", "undistortion_map", "read_opencv",
           "tsai_from_opencv", "image_grid", "LINESCAN_FORMAT"]

#: ``format`` of the line-scan camera description (:func:`linescan_description`)
LINESCAN_FORMAT = "foodvision.linescan-camera"


def _check_size(image_size) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (width, height) in pixels, got {image_size!r}") from None
    if w < 2 or h < 2:
        raise ValueError(f"image_size must be at least 2 x 2 pixels, got {w} x {h}")
    return w, h


def image_grid(image_size, n: int = 41) -> np.ndarray:
    """A grid of ``n x n`` pixels (col, row) spanning the whole frame, corners included, shape (n*n, 2)."""
    w, h = _check_size(image_size)
    c, r = np.meshgrid(np.linspace(0.0, w - 1.0, n), np.linspace(0.0, h - 1.0, n))
    return np.column_stack([c.ravel(), r.ravel()])


def _pinhole(camera: TsaiCamera) -> tuple[float, float]:
    s = camera.sensor
    return camera.f * s.sx / s.dpx, camera.f / s.dpy


# ============================================================================= OpenCV / ROS


@dataclass(frozen=True)
class OpenCVIntrinsics:
    """OpenCV's pinhole + plumb-bob intrinsics fitted to a Tsai camera.

    Attributes
    ----------
    camera_matrix : ndarray, shape (3, 3)
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    distortion : ndarray, shape (5,)
        ``k1, k2, p1, p2, k3`` (``p1 = p2 = 0``: Tsai's model is radial).
    image_size : (int, int)
        (width, height) of the frame the fit covers.
    fit_max_px, fit_rms_px : float
        Largest and RMS distance between the OpenCV and the Tsai mapping on a
        grid over the whole frame, pixels.
    """

    camera_matrix: np.ndarray
    distortion: np.ndarray
    image_size: tuple[int, int]
    fit_max_px: float
    fit_rms_px: float


def opencv_intrinsics(camera: TsaiCamera, image_size, *, n_grid: int = 41) -> OpenCVIntrinsics:
    """Fit OpenCV's ``k1, k2, k3`` to a Tsai camera's distortion over the whole frame.

    Parameters
    ----------
    camera : TsaiCamera
    image_size : (int, int)
        (width, height), pixels.
    n_grid : int, default 41
        The fit uses an ``n_grid x n_grid`` grid of distorted pixels over the
        frame.

    Returns
    -------
    OpenCVIntrinsics

    Notes
    -----
    For a grid pixel, Tsai's undistortion gives the normalised undistorted
    point ``x'``; OpenCV must map ``x'`` back to the pixel.  The pixel error is
    linear in ``k1, k2, k3`` (``fx x' (k1 r^2 + k2 r^4 + k3 r^6)`` along x,
    the same with ``fy`` along y), so the fit is an exact linear least squares
    on the pixel error.
    """
    if not isinstance(camera, TsaiCamera):
        raise TypeError(f"camera must be a TsaiCamera, got {type(camera).__name__}")
    size = _check_size(image_size)
    fx, fy = _pinhole(camera)
    px = image_grid(size, n_grid)
    pu = camera.undistort_pixels(px)
    xp, yp = (pu[:, 0] - camera.cx) / fx, (pu[:, 1] - camera.cy) / fy
    r2 = xp * xp + yp * yp
    A = np.concatenate([fx * xp[:, None] * np.column_stack([r2, r2 ** 2, r2 ** 3]),
                        fy * yp[:, None] * np.column_stack([r2, r2 ** 2, r2 ** 3])])
    b = np.concatenate([px[:, 0] - pu[:, 0], px[:, 1] - pu[:, 1]])
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    k = np.linalg.lstsq(A / scale, b, rcond=None)[0] / scale
    res = (A @ k - b).reshape(2, -1)
    e = np.hypot(res[0], res[1])
    K = np.array([[fx, 0.0, camera.cx], [0.0, fy, camera.cy], [0.0, 0.0, 1.0]])
    return OpenCVIntrinsics(K, np.array([k[0], k[1], 0.0, 0.0, k[2]]), size, float(e.max()),
                            float(np.sqrt(np.mean(e * e))))


def _rodrigues(R: np.ndarray) -> np.ndarray:
    import cv2
    return cv2.Rodrigues(np.ascontiguousarray(R, dtype=np.float64))[0].ravel()


def opencv_yaml(camera: TsaiCamera, image_size, *, name: str | None = None) -> str:
    """The camera as an OpenCV ``cv2.FileStorage`` YAML document.

    Nodes: ``image_width``, ``image_height``, ``camera_matrix`` (3 x 3),
    ``distortion_model`` (``plumb_bob``), ``distortion_coefficients`` (1 x 5:
    k1, k2, p1, p2, k3), ``rvec`` (3 x 1, Rodrigues of ``R_cam_world``),
    ``tvec`` (3 x 1, mm), ``fit_max_px``, ``fit_rms_px`` (the distortion fit
    error, see :func:`opencv_intrinsics`), ``units``, ``camera_name``.

    Returns
    -------
    str
        Read it back with ``cv2.FileStorage(path, cv2.FILE_STORAGE_READ)``.
    """
    import cv2
    ocv = opencv_intrinsics(camera, image_size)
    fs = cv2.FileStorage("calibration.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.writeComment(" foodvision Tsai calibration exported to OpenCV's pinhole + plumb_bob model; the "
                    "distortion is fitted over the whole image, fit_max_px / fit_rms_px give the fit error", False)
    fs.write("camera_name", name or "")
    fs.write("image_width", int(ocv.image_size[0]))
    fs.write("image_height", int(ocv.image_size[1]))
    fs.write("camera_matrix", ocv.camera_matrix)
    fs.write("distortion_model", "plumb_bob")
    fs.write("distortion_coefficients", ocv.distortion.reshape(1, 5))
    fs.write("rvec", _rodrigues(camera.R).reshape(3, 1))
    fs.write("tvec", np.asarray(camera.T, dtype=np.float64).reshape(3, 1))
    fs.write("fit_max_px", ocv.fit_max_px)
    fs.write("fit_rms_px", ocv.fit_rms_px)
    fs.write("units", "camera_matrix px; tvec mm (world frame of the calibration, Z_w = 0 on the target)")
    return fs.releaseAndGetString()


def _yaml_list(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.ravel(v)) + "]"


def ros_camera_info_yaml(camera: TsaiCamera, image_size, *, name: str | None = None) -> str:
    """The camera as a ROS ``camera_info`` YAML (the ``camera_calibration_parsers`` layout).

    Keys: ``image_width``, ``image_height``, ``camera_name``,
    ``camera_matrix`` (K, 3 x 3), ``distortion_model`` (``plumb_bob``),
    ``distortion_coefficients`` (D: k1, k2, p1, p2, k3),
    ``rectification_matrix`` (R: identity, a monocular camera),
    ``projection_matrix`` (P = [K | 0], 3 x 4), each matrix as ``{rows, cols,
    data}`` in row-major order.  The distortion fit error (px) is in the
    leading comment lines.
    """
    ocv = opencv_intrinsics(camera, image_size)
    K = ocv.camera_matrix
    P = np.column_stack([K, np.zeros(3)])
    lines = ["# foodvision Tsai calibration as ROS camera_info (plumb_bob fitted over the whole image)",
             f"# fit_max_px: {ocv.fit_max_px!r}", f"# fit_rms_px: {ocv.fit_rms_px!r}",
             f"image_width: {ocv.image_size[0]}", f"image_height: {ocv.image_size[1]}",
             f"camera_name: {name or 'camera'}"]
    for key, rows, cols, data in (("camera_matrix", 3, 3, K), ("distortion_model", 0, 0, None),
                                  ("distortion_coefficients", 1, 5, ocv.distortion),
                                  ("rectification_matrix", 3, 3, np.eye(3)), ("projection_matrix", 3, 4, P)):
        if data is None:
            lines.append(f"{key}: plumb_bob")
            continue
        lines += [f"{key}:", f"  rows: {rows}", f"  cols: {cols}", f"  data: {_yaml_list(data)}"]
    return "\n".join(lines) + "\n"


def undistortion_map(camera: TsaiCamera, image_size) -> tuple[np.ndarray, np.ndarray]:
    """For every pixel of the undistorted image, where it is in the camera's (distorted) image.

    The same maps as ``cv2.initUndistortRectifyMap(K, D, None, K, size,
    cv2.CV_32FC1)`` with ``K`` the camera's pinhole matrix, computed from
    Tsai's exact model (for ``cv2.remap``).

    Returns
    -------
    map_x, map_y : ndarray, shape (height, width), float32
        Source column and row of each output pixel; NaN beyond the fold of a
        barrel distortion.
    """
    w, h = _check_size(image_size)
    c, r = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    src = camera.distort_pixels(np.column_stack([c.ravel(), r.ravel()]))
    return src[:, 0].reshape(h, w).astype(np.float32), src[:, 1].reshape(h, w).astype(np.float32)


# ============================================================================= HALCON


def halcon_division(camera: TsaiCamera, image_size, *, n_grid: int = 41) -> dict[str, Any]:
    """HALCON's area-scan division-model parameters fitted to a Tsai camera.

    Returns
    -------
    dict
        ``focus`` (m), ``kappa`` (1/m^2), ``sx``, ``sy`` (m, cell width and
        height), ``cx``, ``cy`` (px), ``image_width``, ``image_height``,
        ``fit_max_px``, ``fit_rms_px``.

    Notes
    -----
    The image-plane coordinates are Tsai's distorted sensor coordinates
    (``Sx = dpx / sx``, ``Sy = dpy``), so only the distortion is fitted: for
    every grid pixel, Tsai's undistorted radius ``ru`` is mapped back by
    HALCON's inverse ``r~ = 2 ru / (1 + sqrt(1 - 4 kappa ru^2))`` and
    ``kappa`` minimises the pixel distance to the grid pixel (started from
    ``-kappa1``, exact to first order).
    """
    if not isinstance(camera, TsaiCamera):
        raise TypeError(f"camera must be a TsaiCamera, got {type(camera).__name__}")
    w, h = _check_size(image_size)
    s = camera.sensor
    sxm, sym = s.dpx / s.sx * 1e-3, s.dpy * 1e-3
    px = image_grid((w, h), n_grid)
    xd, yd = (px[:, 0] - camera.cx) * sxm, (px[:, 1] - camera.cy) * sym  # metres
    rd2 = xd * xd + yd * yd
    k_m = camera.kappa1 * 1e6  # 1/mm^2 -> 1/m^2
    ru = np.sqrt(rd2) * (1.0 + k_m * rd2)
    pix_r = np.hypot(xd / sxm, yd / sym)  # distance of the grid pixel from the centre, px
    rd = np.sqrt(rd2)
    ok = rd > 0

    def err(q):
        kap = q[0]
        disc = np.clip(1.0 - 4.0 * kap * ru[ok] ** 2, 0.0, None)
        rh = 2.0 * ru[ok] / (1.0 + np.sqrt(disc))
        return (rh / rd[ok] - 1.0) * pix_r[ok]

    sol = least_squares(err, [-k_m], x_scale=[max(abs(k_m), 1.0)], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    e = np.abs(err(sol.x))
    return {"focus": camera.f * 1e-3, "kappa": float(sol.x[0]), "sx": sxm, "sy": sym, "cx": camera.cx,
            "cy": camera.cy, "image_width": w, "image_height": h,
            "fit_max_px": float(e.max()) if e.size else 0.0,
            "fit_rms_px": float(np.sqrt(np.mean(e * e))) if e.size else 0.0}


def halcon_cam_par_text(camera: TsaiCamera, image_size) -> str:
    """HALCON's camera-parameter text file (``read_cam_par``) for the area-scan division model.

    The distortion fit error (px) is in the comment lines at the top.
    """
    p = halcon_division(camera, image_size)
    rows = [("Focus", "foc", p["focus"], "DOUBLE:0.0:", "Focal length of the lens"),
            ("Kappa", "kappa", p["kappa"], "DOUBLE::", "Radial distortion coefficient"),
            ("Sx", "sx", p["sx"], "DOUBLE:0.0:", "Width of a cell on the sensor"),
            ("Sy", "sy", p["sy"], "DOUBLE:0.0:", "Height of a cell on the sensor"),
            ("Cx", "cx", p["cx"], "DOUBLE::", "X-coordinate of the image center"),
            ("Cy", "cy", p["cy"], "DOUBLE::", "Y-coordinate of the image center"),
            ("ImageWidth", "imgw", p["image_width"], "INT:1:32768", "Width of the images"),
            ("ImageHeight", "imgh", p["image_height"], "INT:1:32768", "Height of the images")]
    out = ["# INTERNAL CAMERA PARAMETERS", "#",
           "# foodvision Tsai calibration as HALCON area_scan_division; kappa fitted over the whole image:",
           f"# fit_max_px {p['fit_max_px']:.6g}  fit_rms_px {p['fit_rms_px']:.6g}", "",
           "ParGroup: Camera: Parameter;", '\t"Internal camera parameters";', ""]
    for name, short, val, typ, desc in rows:
        v = str(val) if isinstance(val, int) else f"{val:.12g}"
        out += [f"{name}:{short}:\t{v};", f"\t{typ};", f'\t"{desc}";', ""]
    return "\n".join(out)


def _gba_angles(R: np.ndarray) -> tuple[float, float, float]:
    """(alpha, beta, gamma) in radians with ``R = Rx(alpha) Ry(beta) Rz(gamma)``."""
    beta = math.asin(max(-1.0, min(1.0, float(R[0, 2]))))
    if abs(math.cos(beta)) < 1e-12:  # gimbal lock: gamma = 0
        return math.atan2(float(R[2, 1]), float(R[1, 1])), beta, 0.0
    return math.atan2(-float(R[1, 2]), float(R[2, 2])), beta, math.atan2(-float(R[0, 1]), float(R[0, 0]))


def halcon_pose_text(camera: TsaiCamera) -> str:
    """HALCON's pose text file (``read_pose``) of the world (target) frame in the camera frame.

    Pose type 0 (``Rp+T``, ``gba``, ``point``): ``P_cam = R P_world + T`` with
    ``R = Rx(alpha) Ry(beta) Rz(gamma)``, angles in degrees, ``T`` in metres.
    """
    a, b, g = (math.degrees(v) for v in _gba_angles(camera.R))
    t = np.asarray(camera.T) * 1e-3
    return ("# 3D POSE PARAMETERS: rotation and translation\n\n# Used representation type:\nf 0\n\n"
            f"# Rotation angles [deg] or Rodriguez vector:\nr {a:.12g} {b:.12g} {g:.12g}\n\n"
            f"# Translation vector (x y z [m]):\nt {t[0]:.12g} {t[1]:.12g} {t[2]:.12g}\n")


# ============================================================================= X-ray line-scan camera


def linescan_description(camera: LineScanCamera, *, n_pixels: int | None = None, name: str | None = None
                         ) -> dict[str, Any]:
    """The X-ray line-scan camera as a self-describing dict (written as JSON or YAML).

    No standard format exists for a 1-D fan-beam camera; this one holds the
    projective model and the physical layout it implies (``docs/camera.md``).

    Returns
    -------
    dict
        ``format`` (:data:`LINESCAN_FORMAT`), ``format_version`` (1),
        ``name``, ``model`` (the projection in words), ``H`` (2 x 3:
        ``s (u, 1) = H (Xw, Yw, 1)``, world mm -> detector px),
        ``parameters`` (``f``, ``u0`` px, ``theta`` rad, ``tx``, ``ty`` mm),
        ``focal_spot_xy_mm``, ``detector``: ``pixel_mm``, ``n_pixels``
        (or null), ``origin_xy_mm`` (world position of the centre of pixel
        0), ``direction_xy`` (unit vector in which the index grows),
        ``principal_point_xy_mm`` (the foot of the perpendicular from the
        focal spot), ``source_detector_mm``, ``index_direction``; ``frames``
        and ``units``.
    """
    if not isinstance(camera, LineScanCamera):
        raise TypeError(f"camera must be a LineScanCamera, got {type(camera).__name__}")
    S = camera.source_xy
    R = camera.R
    a = R[0]  # camera x axis in world coordinates (rows of R_xray_world)
    n = R[1]  # central-ray direction (depth s grows along it)
    d = camera.source_detector_mm
    sgn = 1.0 if camera.f > 0 else -1.0
    foot = S + d * n
    origin = foot + camera.u0 * sgn * camera.pixel_mm * a
    direction = -sgn * a
    return {
        "format": LINESCAN_FORMAT, "format_version": 1, "name": name,
        "model": "s * (u, 1) = H @ (Xw, Yw, 1): world beam-plane point (mm) -> detector coordinate u (px), "
                 "s > 0 in front of the focal spot",
        "H": camera.H.tolist(),
        "parameters": {"f": camera.f, "u0": camera.u0, "theta": camera.theta, "tx": camera.tx, "ty": camera.ty},
        "focal_spot_xy_mm": S.tolist(),
        "detector": {"pixel_mm": camera.pixel_mm, "n_pixels": None if n_pixels is None else int(n_pixels),
                     "origin_xy_mm": origin.tolist(), "direction_xy": direction.tolist(),
                     "principal_point_xy_mm": foot.tolist(), "source_detector_mm": d,
                     "index_direction": camera.index_direction},
        "frames": {"world": "beam plane Z_w = 0, Y_w down, belt at Y_w = 0 (docs/conventions.md)"},
        "units": {"length": "mm", "angle": "rad", "u": "detector px (centre of pixel 0 at u = 0)"},
    }


# ============================================================================= import from OpenCV


def read_opencv(path: str | os.PathLike) -> dict[str, Any]:
    """Read an OpenCV calibration (``cv2.FileStorage`` YAML/XML/JSON).

    Accepts the node names of :func:`opencv_yaml`, of OpenCV's calibration
    sample (``camera_matrix``, ``distortion_coefficients``, ``image_width``,
    ``image_height``) and the common alternatives ``K`` / ``D``,
    ``dist_coeffs``, ``rvec`` / ``tvec`` (or ``extrinsic_parameters`` rows).

    Returns
    -------
    dict
        ``camera_matrix`` (3, 3), ``distortion`` (n,), ``image_size`` (w, h)
        or None, ``rvec`` (3,) or None, ``tvec`` (3,) or None.

    Raises
    ------
    FileNotFoundError, ValueError
        Naming the file and the missing or malformed node.
    """
    import cv2
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"OpenCV calibration '{p}' does not exist")
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise ValueError(f"'{p}' is not an OpenCV FileStorage file: {exc}") from None
    if not fs.isOpened():
        raise ValueError(f"'{p}' is not an OpenCV FileStorage file (YAML, XML or JSON written by cv2.FileStorage)")

    def node(*names):
        for nm in names:
            nd = fs.getNode(nm)
            if not nd.empty():
                return nd
        return None

    def mat(*names):
        nd = node(*names)
        if nd is None:
            return None
        m = nd.mat()
        if m is None:  # a plain sequence
            m = np.array([nd.at(i).real() for i in range(nd.size())])
        return np.asarray(m, dtype=np.float64)

    K = mat("camera_matrix", "K", "cameraMatrix", "intrinsic")
    if K is None or K.shape != (3, 3):
        raise ValueError(f"'{p}': node 'camera_matrix' (3 x 3) is missing or has shape "
                         f"{None if K is None else K.shape}; expected OpenCV's camera matrix")
    D = mat("distortion_coefficients", "D", "dist_coeffs", "distCoeffs", "distortion")
    D = np.zeros(5) if D is None else D.ravel()
    if D.size not in (4, 5, 8, 12, 14):
        raise ValueError(f"'{p}': 'distortion_coefficients' has {D.size} values; OpenCV uses 4, 5, 8, 12 or 14")
    size = None
    w, h = node("image_width"), node("image_height")
    if w is not None and h is not None:
        size = (int(w.real()), int(h.real()))
    rvec, tvec = mat("rvec", "rvecs"), mat("tvec", "tvecs")
    ext = mat("extrinsic_parameters")
    if (rvec is None or tvec is None) and ext is not None and ext.size >= 6:
        rvec, tvec = ext.ravel()[:3], ext.ravel()[3:6]
    fs.release()
    return {"camera_matrix": K, "distortion": D, "image_size": size,
            "rvec": None if rvec is None else rvec.ravel()[:3], "tvec": None if tvec is None else tvec.ravel()[:3]}


def _undistort_normalised(px: np.ndarray, K: np.ndarray, D: np.ndarray, iters: int = 50) -> np.ndarray:
    """Normalised undistorted points x' of distorted pixels under OpenCV's model, to 1e-9 px.

    ``cv2.undistortPoints`` (a few fixed-point steps) starts; then steps along the pixel residual of
    ``cv2.projectPoints`` until it vanishes (``undistortPoints`` alone leaves ~0.05 px at strong
    distortion).
    """
    import cv2
    x = cv2.undistortPoints(np.ascontiguousarray(px.reshape(-1, 1, 2)), K, D).reshape(-1, 2)
    zero = np.zeros(3)
    for _ in range(iters):
        p = cv2.projectPoints(np.column_stack([x, np.ones(len(x))]).reshape(-1, 1, 3), zero, zero, K, D)[0]
        r = p.reshape(-1, 2) - px
        if np.nanmax(np.abs(r)) < 1e-9:
            break
        x = x - r / np.array([K[0, 0], K[1, 1]])
    return x


def tsai_from_opencv(camera_matrix, distortion, image_size, sensor: SensorConstants, rvec, tvec, *,
                     n_grid: int = 41) -> tuple[TsaiCamera, dict[str, float]]:
    """A Tsai camera equivalent to an OpenCV calibration: the start for a Tsai refinement or for LUTs.

    Parameters
    ----------
    camera_matrix : array_like, shape (3, 3)
        OpenCV's K (zero skew).
    distortion : array_like, shape (n,)
        OpenCV's coefficients (any of its models; applied by
        ``cv2.undistortPoints`` refined against ``cv2.projectPoints``).
    image_size : (int, int)
        (width, height), px: the fit covers this frame.
    sensor : SensorConstants
        The camera's sensor constants (``dx``, ``dy`` in mm set the scale of
        ``f``); ``sx`` is replaced by ``fx dpx / (fy dpy)``.
    rvec, tvec : array_like, shape (3,)
        Extrinsics (Rodrigues; mm, ``P_cam = R P_world + t``), e.g. from
        ``cv2.solvePnP`` on the target.
    n_grid : int, default 41
        The fit uses an ``n_grid x n_grid`` grid of pixels over the frame.

    Returns
    -------
    camera : TsaiCamera
    fit : dict
        ``fit_max_px``, ``fit_rms_px``: distance between Tsai's one-term
        mapping and OpenCV's over the frame.
    """
    import cv2
    K = as_float_array(camera_matrix, "camera_matrix", shape=(3, 3))
    D = as_float_array(distortion, "distortion", ndim=1)
    if abs(K[0, 1]) > 1e-9 * abs(K[0, 0]) or np.any(np.abs(K[2] - [0, 0, 1]) > 1e-12):
        raise ValueError(f"camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {K.tolist()}")
    fx, fy, cx, cy = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    check_positive(fx, "camera_matrix[0, 0] (fx)")
    check_positive(fy, "camera_matrix[1, 1] (fy)")
    size = _check_size(image_size)
    f = fy * sensor.dpy
    sx = fx * sensor.dpx / f
    sens = SensorConstants(dx=sensor.dx, dy=sensor.dy, ncx=sensor.ncx, nfx=sensor.nfx, sx=sx)
    px = image_grid(size, n_grid)
    und = _undistort_normalised(px, K, D)
    xd = sens.dpx * (px[:, 0] - cx) / sx
    yd = sens.dpy * (px[:, 1] - cy)
    rd2 = xd * xd + yd * yd
    # f x' = xd (1 + k rd^2): linear in k, weighted to pixels
    a = np.concatenate([xd * rd2 * sx / sens.dpx, yd * rd2 / sens.dpy])
    b = np.concatenate([(f * und[:, 0] - xd) * sx / sens.dpx, (f * und[:, 1] - yd) / sens.dpy])
    k = float(a @ b / (a @ a)) if a @ a > 0 else 0.0
    R = cv2.Rodrigues(as_float_array(rvec, "rvec", shape=(3,)).reshape(3, 1))[0]
    cam = TsaiCamera(sens, f, k, R, as_float_array(tvec, "tvec", shape=(3,)), cx, cy)
    # fit error in distorted pixels: Tsai's projection of OpenCV's undistorted rays vs the grid
    back = cam.distort_pixels(np.column_stack([fx * und[:, 0] + cx, fy * und[:, 1] + cy]))
    e = np.hypot(*(back - px).T)
    e = e[np.isfinite(e)]
    return cam, {"fit_max_px": float(e.max()), "fit_rms_px": float(np.sqrt(np.mean(e * e)))}
