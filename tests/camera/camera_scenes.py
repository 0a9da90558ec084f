"""Random plausible cameras and targets for the camera tests (seeded numpy RNGs)."""

from __future__ import annotations

import numpy as np

from foodvision.camera import LineScanCamera, SensorConstants, TsaiCamera

PULNIX = SensorConstants(dx=0.0074, dy=0.0074, ncx=640, nfx=640)


def random_ccd(rng: np.random.Generator, *, tilt_deg=(30.0, 55.0)) -> TsaiCamera:
    """A CCD looking at the plane Zw = 0 from distance 300-500 mm, tilted ``tilt_deg`` from the normal,
    from upstream (looking toward +Z_w, like A1/A2) or downstream (toward -Z_w, like B1/B2)."""
    side = rng.choice([-1.0, 1.0])
    tilt = np.radians(rng.uniform(*tilt_deg))
    az = rng.uniform(-np.pi, np.pi)
    dist = rng.uniform(300.0, 500.0)
    target = np.array([rng.uniform(-10, 10), rng.uniform(-40, -20), 0.0])
    view = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), side * np.cos(tilt)])
    roll_up = np.array([np.cos(rng.uniform(0, 2 * np.pi)), np.sin(rng.uniform(0, 2 * np.pi)), 0.0])
    if abs(roll_up @ view) > 0.9 * np.linalg.norm(roll_up):
        roll_up = np.array([0.0, -1.0, 0.0])
    f = rng.uniform(9.0, 16.0)
    kappa1 = rng.uniform(-2e-3, 2e-3)
    return TsaiCamera.look_at(PULNIX, f, kappa1, eye=target - dist * view, target=target, up=roll_up,
                              cx=320 + rng.uniform(-8, 8), cy=240 + rng.uniform(-8, 8))


def visible_grid(cam: TsaiCamera, pitch: float = 8.0, extent: float = 200.0, margin: float = 20.0,
                 shape=(480, 640)) -> np.ndarray:
    """Grid points of Zw = 0 around the optical axis that the camera images inside the frame."""
    c = cam.unproject_to_plane(np.array([[cam.cx, cam.cy]]))[0]
    g = np.arange(-extent, extent + 1e-9, pitch)
    X, Y = np.meshgrid(c[0] + g, c[1] + g)
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    px = cam.project(P)
    ok = (np.isfinite(px).all(axis=1) & (px[:, 0] > margin) & (px[:, 0] < shape[1] - margin)
          & (px[:, 1] > margin) & (px[:, 1] < shape[0] - margin))
    return P[ok]


def random_xray(rng: np.random.Generator) -> LineScanCamera:
    """Source 550-800 mm above the belt, detector 40-100 mm below, slightly tilted, either mounting."""
    src = (rng.uniform(-20, 20), -rng.uniform(550, 800))
    sign = rng.choice([-1.0, 1.0])
    tilt = rng.uniform(-0.03, 0.03)
    origin = (sign * -256.0, rng.uniform(40, 100))
    return LineScanCamera.from_geometry(src, origin, (sign, tilt), pixel_mm=0.4)


def pins(n_across: int = 13, heights=(-50.0, -30.0, -10.0), half_width: float = 150.0) -> np.ndarray:
    X, Y = np.meshgrid(np.linspace(-half_width, half_width, n_across), np.asarray(heights))
    return np.column_stack([X.ravel(), Y.ravel()])
