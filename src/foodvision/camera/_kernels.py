"""Vectorised numerical kernels of the camera models (private).

Everything here works on plain float64 numpy arrays that the public API has
already validated; nothing here checks its input.
"""

from __future__ import annotations

import numba
import numpy as np

# ----------------------------------------------------------------------------- rotations


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _drot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, -c], [0.0, c, -s]])


def _drot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])


def _drot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def euler_to_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """Tsai/Willson rotation ``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` (radians)."""
    return rot_z(rz) @ rot_y(ry) @ rot_x(rx)


def euler_derivatives(rx: float, ry: float, rz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dR/drx, dR/dry, dR/drz of :func:`euler_to_matrix`."""
    Rx, Ry, Rz = rot_x(rx), rot_y(ry), rot_z(rz)
    return Rz @ Ry @ _drot_x(rx), Rz @ _drot_y(ry) @ Rx, _drot_z(rz) @ Ry @ Rx


def matrix_to_euler(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`euler_to_matrix` (ry in [-pi/2, pi/2])."""
    ry = float(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))
    rx = float(np.arctan2(R[2, 1], R[2, 2]))
    rz = float(np.arctan2(R[1, 0], R[0, 0]))
    return rx, ry, rz


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation matrix (det +1) nearest to ``M`` in the Frobenius norm."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


# ----------------------------------------------------------------------------- radial distortion


def undistort_sensor(xd: np.ndarray, yd: np.ndarray, kappa1: float) -> tuple[np.ndarray, np.ndarray]:
    """Tsai eq. 4.6: ``(xu, yu) = (1 + kappa1 rd^2) (xd, yd)``, sensor mm."""
    g = 1.0 + kappa1 * (xd * xd + yd * yd)
    return xd * g, yd * g


def distort_sensor(xu: np.ndarray, yu: np.ndarray, kappa1: float,
                   n_iter: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Invert eq. 4.6: solve ``rd (1 + kappa1 rd^2) = ru`` for ``rd`` by Newton.

    Newton on ``g(r) = r + k r^3 - ru`` started at ``r = ru`` converges
    monotonically: for ``k > 0`` ``g`` is convex and ``g(ru) > 0`` (iterates
    decrease to the root); for ``k < 0`` ``g`` is concave on ``r >= 0`` and
    ``g(ru) < 0`` (iterates increase to the root, which exists only while
    ``ru <= 2 / (3 sqrt(-3 k))``, the image of the fold radius
    ``1 / sqrt(-3 k)``).  Points beyond the fold are returned as NaN: no
    distorted point maps there.
    """
    ru = np.hypot(xu, yu)
    rd = ru.copy()
    if kappa1 != 0.0:
        for _ in range(n_iter):
            g = rd + kappa1 * rd ** 3 - ru
            dg = 1.0 + 3.0 * kappa1 * rd * rd
            step = g / dg
            rd = rd - step
            if np.all(np.abs(step) <= 1e-15 * (1.0 + ru)):
                break
        if kappa1 < 0.0:
            fold = 1.0 / np.sqrt(-3.0 * kappa1)
            bad = (rd > fold) | (ru > 2.0 * fold / 3.0 * (1.0 + 1e-12))
            rd = np.where(bad, np.nan, rd)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(ru > 0.0, rd / np.where(ru > 0.0, ru, 1.0), 1.0)
    return xu * scale, yu * scale


def distort_jacobians(xd: np.ndarray, yd: np.ndarray, kappa1: float) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of the distorted point (xd, yd) w.r.t. (xu, yu) and kappa1.

    From the implicit relation ``xu = xd (1 + k |xd|^2)``:
    ``A d(xd) = d(xu) - xd |xd|^2 dk`` with
    ``A = (1 + k r^2) I + 2 k xd xd^T``, whose inverse is closed-form.

    Returns
    -------
    Ainv : (N, 2, 2)
        d(xd, yd) / d(xu, yu).
    dk : (N, 2)
        d(xd, yd) / d kappa1.
    """
    r2 = xd * xd + yd * yd
    a = 1.0 + kappa1 * r2
    b = 2.0 * kappa1
    v = np.stack([xd, yd], axis=-1)
    outer = v[:, :, None] * v[:, None, :]
    eye = np.eye(2)[None]
    Ainv = (eye - (b / (a + b * r2))[:, None, None] * outer) / a[:, None, None]
    dk = -np.einsum("nij,nj->ni", Ainv, v * r2[:, None])
    return Ainv, dk


# ----------------------------------------------------------------------------- bilinear lookup


@numba.njit(cache=True, fastmath=False)
def bilinear_many(tables: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of K stacked (H, W) tables at sub-pixel points.

    ``tables`` (K, H, W) float32/64; ``cols``, ``rows`` (N,) float64 in the
    pixel convention (centre of the top-left pixel is (0, 0)).  A point outside
    ``[0, W-1] x [0, H-1]`` or with a NaN among its neighbours of non-zero weight gives NaN.
    Returns (K, N) float64.
    """
    K, H, W = tables.shape
    N = cols.shape[0]
    out = np.empty((K, N), dtype=np.float64)
    for n in range(N):
        c = cols[n]
        r = rows[n]
        if not (c >= 0.0 and r >= 0.0 and c <= W - 1 and r <= H - 1):
            for k in range(K):
                out[k, n] = np.nan
            continue
        c0 = int(np.floor(c))
        r0 = int(np.floor(r))
        if c0 >= W - 1:
            c0 = W - 2 if W > 1 else 0
        if r0 >= H - 1:
            r0 = H - 2 if H > 1 else 0
        c1 = min(c0 + 1, W - 1)
        r1 = min(r0 + 1, H - 1)
        fc = c - c0
        fr = r - r0
        w00 = (1.0 - fr) * (1.0 - fc)
        w01 = (1.0 - fr) * fc
        w10 = fr * (1.0 - fc)
        w11 = fr * fc
        for k in range(K):
            # a neighbour of exactly zero weight does not contribute (so a
            # point exactly on a valid pixel next to a NaN pixel stays valid)
            acc = 0.0
            if w00 > 0.0:
                acc += w00 * tables[k, r0, c0]
            if w01 > 0.0:
                acc += w01 * tables[k, r0, c1]
            if w10 > 0.0:
                acc += w10 * tables[k, r1, c0]
            if w11 > 0.0:
                acc += w11 * tables[k, r1, c1]
            out[k, n] = acc
    return out


# ----------------------------------------------------------------------------- LUT kernel


@numba.njit(cache=True, fastmath=False)
def ccd_xray_lut_kernel(h: int, w: int, ccd: np.ndarray, R: np.ndarray, T: np.ndarray, xr: np.ndarray,
                        hmin: float, hmax: float, xmin: float, xmax: float,
                        position: np.ndarray, path: np.ndarray, height: np.ndarray, x_w: np.ndarray) -> None:
    """One pass over the CCD pixels: undistort, intersect Zw = 0, project to the detector, path length.

    ``ccd = (f, kappa1, cx, cy, dpx, dpy, sx)``; ``R``, ``T`` world -> camera;
    ``xr = (f', u0', theta, tx, ty)``.  Writes float32 tables of shape (h, w),
    NaN where the ray misses the plane (or meets it behind the camera), the
    point leaves ``[hmin, hmax] x [xmin, xmax]`` (height -Yw, Xw) or is not in
    front of the source.  Same maths as TsaiCamera.unproject_to_plane,
    LineScanCamera.project and LineScanCamera.path_length.
    """
    f, k, cx, cy, dpx, dpy, sx = ccd[0], ccd[1], ccd[2], ccd[3], ccd[4], ccd[5], ccd[6]
    ff, u0, th, tx, ty = xr[0], xr[1], xr[2], xr[3], xr[4]
    ct, st = np.cos(th), np.sin(th)
    # focal spot -R^T t
    sxw = -(ct * tx - st * ty)
    syw = -(st * tx + ct * ty)
    r3x, r3y, r3z = R[0, 2], R[1, 2], R[2, 2]
    num = r3x * T[0] + r3y * T[1] + r3z * T[2]
    nan = np.float32(np.nan)
    for i in range(h):
        yd = dpy * (i - cy)
        for j in range(w):
            xd = dpx * (j - cx) / sx
            g = 1.0 + k * (xd * xd + yd * yd)
            dx, dy, dz = xd * g, yd * g, f
            den = dx * r3x + dy * r3y + dz * r3z
            ok = den != 0.0
            lam = num / den if ok else -1.0
            if not (lam > 0.0):
                position[i, j] = nan
                path[i, j] = nan
                height[i, j] = nan
                x_w[i, j] = nan
                continue
            px_ = lam * dx - T[0]
            py_ = lam * dy - T[1]
            pz_ = lam * dz - T[2]
            Xw = R[0, 0] * px_ + R[1, 0] * py_ + R[2, 0] * pz_
            Yw = R[0, 1] * px_ + R[1, 1] * py_ + R[2, 1] * pz_
            hh = -Yw
            s = -st * Xw + ct * Yw + ty
            dys = Yw - syw
            if not (hh >= hmin and hh <= hmax and Xw >= xmin and Xw <= xmax and s > 0.0 and dys > 0.0):
                position[i, j] = nan
                path[i, j] = nan
                height[i, j] = nan
                x_w[i, j] = nan
                continue
            x = ct * Xw + st * Yw + tx
            position[i, j] = u0 - ff * x / s
            if Yw >= 0.0:
                path[i, j] = 0.0
            else:
                path[i, j] = (-Yw / dys) * np.sqrt((Xw - sxw) ** 2 + dys * dys)
            height[i, j] = hh
            x_w[i, j] = Xw
