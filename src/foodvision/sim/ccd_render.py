"""CCD frame rendering of the twin: textured scenes, laser stripes, occlusion, blur, noise.

Two paths produce the noise-free grey image of one camera at one tick:

* a scene with a ``render_ccd`` hook (the calibration model) ray-casts itself
  through the TRUE camera (:mod:`foodvision.sim._kernels`);
* any other scene is a height field: :func:`stripe_image` cuts it with the
  laser sheet, projects the stripe through the true camera, drops the points
  whose line of sight to the camera is blocked by the surface (occlusion: a
  camera does not see the far flank), and draws the stripe with the sheet's
  projected thickness and laser speckle.

:func:`finish_frame` then applies the optical blur (Gaussian), read noise and
8-bit quantisation.
"""

from __future__ import annotations

import cv2
import numpy as np

from foodvision.sim.rig import CCDSpec, LaserSpec

__all__ = ["stripe_points", "stripe_image", "finish_frame", "render_frame"]


def stripe_points(scene, tick: int, pitch: float, laser: LaserSpec, x: np.ndarray) -> np.ndarray:
    """World points (N, 3) where the laser sheet meets the surface, at sample positions ``x`` (N,) mm."""
    x = np.asarray(x, dtype=np.float64)
    shift = tick * pitch
    y = np.zeros_like(x)
    for _ in range(3):  # fixed point: the sheet's Z depends on the height where it lands
        z = laser.z_at(x, y)
        y = -np.asarray(scene.surface_height(x, z - shift), dtype=np.float64)
    return np.column_stack([x, y, laser.z_at(x, y)])


def _visible(scene, points: np.ndarray, centre: np.ndarray, shift: float, max_height: float = 120.0,
             n_steps: int = 48) -> np.ndarray:
    """True where the segment from a surface point to the camera centre clears the surface."""
    P = points
    vis = np.ones(len(P), dtype=bool)
    dy = centre[1] - P[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        tmax = np.clip((-max_height - P[:, 1]) / dy, 0.0, 1.0)
    for k in range(1, n_steps + 1):
        t = tmax * k / n_steps
        Q = P + t[:, None] * (centre[None, :] - P)
        h = np.asarray(scene.surface_height(Q[:, 0], Q[:, 2] - shift), dtype=np.float64)
        vis &= ~(h > -Q[:, 1] + 0.05)
    return vis


def stripe_image(scene, ccd: CCDSpec, tick: int, pitch: float, laser: LaserSpec, rng: np.random.Generator,
                 x_range: tuple[float, float] = (-170.0, 170.0), step_mm: float = 0.08,
                 speckle_contrast: float = 0.25, background: float = 6.0) -> np.ndarray:
    """Noise-free (but speckled) float image of the laser stripe on a height-field scene.

    Returns
    -------
    ndarray, shape (height, width), float32 grey levels.
    """
    cam = ccd.camera()
    x = np.arange(x_range[0], x_range[1], step_mm)
    P = stripe_points(scene, tick, pitch, laser, x)
    vis = _visible(scene, P, cam.center_world, tick * pitch)
    px = cam.project(P)
    # projected thickness of the sheet (pixels) and sample spacing along the stripe
    px_dz = cam.project(P + np.array([0.0, 0.0, laser.sigma_mm]))
    sig = np.nanmedian(np.hypot(*(px_dz - px).T))
    spacing = np.hypot(*np.gradient(px, axis=0).T)
    ok = vis & np.isfinite(px).all(axis=1) & (px[:, 0] > -2) & (px[:, 0] < ccd.width + 1) & \
        (px[:, 1] > -2) & (px[:, 1] < ccd.height + 1) & np.isfinite(spacing)
    H, W = ccd.height, ccd.width
    acc = np.zeros((H + 4, W + 4), np.float64)
    if ok.any():
        c, r, w = px[ok, 0] + 2, px[ok, 1] + 2, spacing[ok]
        c0, r0 = np.floor(c).astype(int), np.floor(r).astype(int)
        fc, fr = c - c0, r - r0
        for dc, dr, ww in ((0, 0, (1 - fc) * (1 - fr)), (1, 0, fc * (1 - fr)), (0, 1, (1 - fc) * fr), (1, 1, fc * fr)):
            np.add.at(acc, (np.clip(r0 + dr, 0, H + 3), np.clip(c0 + dc, 0, W + 3)), w * ww)
    acc = acc[2:H + 2, 2:W + 2]
    sig = float(np.clip(sig if np.isfinite(sig) else 1.0, 0.5, 10.0))
    img = cv2.GaussianBlur(acc, (0, 0), sigmaX=0.6, sigmaY=sig) * (np.sqrt(2 * np.pi) * sig)
    if speckle_contrast > 0:
        k = 1.0 / speckle_contrast ** 2
        speck = rng.gamma(k, 1.0 / k, img.shape)
        img = img * cv2.GaussianBlur(speck, (0, 0), 0.7)
    return (background + ccd.laser_peak * img).astype(np.float32)


def finish_frame(image: np.ndarray, ccd: CCDSpec, rng: np.random.Generator) -> np.ndarray:
    """Optical blur, read noise, 8-bit quantisation: float grey image -> uint8 (H, W)."""
    img = np.asarray(image, dtype=np.float32)
    if ccd.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(ccd.blur_sigma_px))
    if ccd.noise_sigma > 0:
        img = img + np.float32(ccd.noise_sigma) * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def render_frame(scene, ccd: CCDSpec, tick: int, pitch: float, laser: LaserSpec,
                 rng: np.random.Generator) -> np.ndarray:
    """One 8-bit frame (H, W) of ``ccd`` at ``tick``: the scene's own renderer if it has one, else the stripe."""
    if hasattr(scene, "render_ccd"):
        img = scene.render_ccd(ccd, tick, pitch, laser)
    else:
        img = stripe_image(scene, ccd, tick, pitch, laser, rng)
    return finish_frame(img, ccd, rng)
