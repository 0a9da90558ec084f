"""Scenes the rig twin renders: the protocol, the calibration model, the empty belt.

A scene lives in the *scene frame*, fixed to the belt and equal to the world
frame at tick 0 (``docs/conventions.md``): at tick k the beam plane Z_w = 0
cuts the scene at ``z = -k * pitch``.  The twin asks a scene two things:

X-ray
    ``xray_path_lengths(z, source_xy, directions) -> {material: (M, N)}``:
    the length (mm) of each fan-beam ray (focal spot ``source_xy`` (2,) in
    world X_w, Y_w, unit ``directions`` (N, 2) in the beam plane) inside each
    material, for each of the M scene slices ``z`` (M,).  The twin turns them
    into transmission (Beer-Lambert with the rig's ``mu_per_mm``, or any
    callable the caller passes, e.g. a beam-hardening spectrum).
Laser
    ``surface_height(x, z) -> h`` (same shape): height (mm >= 0) of the top
    surface above the belt at scene (x, z); 0 on the bare belt.  The twin cuts
    it with the laser sheet, projects the stripe into each CCD through the
    true camera, tests occlusion along the line of sight, and adds blur,
    speckle and noise (:func:`foodvision.sim.ccd_render.stripe_image`).
    A scene may instead provide ``render_ccd(ccd, tick, pitch, laser) -> float
    image`` when it has texture the height field cannot carry (the printed
    dots of the calibration model); the twin still adds blur and noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from foodvision.sim import _kernels
from foodvision.sim.rig import CalibrationModelSpec

__all__ = ["Scene", "EmptyBelt", "CalibrationBlock", "realise_model"]


@runtime_checkable
class Scene(Protocol):
    """What the twin needs from anything on the belt (see the module docstring)."""

    def xray_path_lengths(self, z: np.ndarray, source_xy: np.ndarray,
                          directions: np.ndarray) -> dict[str, np.ndarray]: ...

    def surface_height(self, x: np.ndarray, z: np.ndarray) -> np.ndarray: ...


class EmptyBelt:
    """The bare belt: no attenuation, height 0 everywhere."""

    def xray_path_lengths(self, z, source_xy, directions):
        return {}

    def surface_height(self, x, z):
        return np.zeros(np.broadcast(np.asarray(x), np.asarray(z)).shape)


@dataclass
class CalibrationBlock:
    """One realised calibration model on the belt (fig. 4.7), with its imperfections.

    Attributes
    ----------
    spec : CalibrationModelSpec
        The design.
    z_back : float
        Scene Z of the back (leading, downstream-facing) face, mm; the front
        face is at ``z_back - spec.length``.
    dots_front, dots_back : ndarray, shape (n_rows, n_cols, 3)
        Actual printed dots (X_w, Y_w, radius mm); radius 0 marks a dot not printed.
    pins : ndarray, shape (P, 3)
        Actual pin axes (X_w, Y_w) and radius.
    smudges_front, smudges_back : ndarray, shape (S, 3)
        Dark specks (X, Y, radius) on each face.
    """

    spec: CalibrationModelSpec
    z_back: float
    dots_front: np.ndarray
    dots_back: np.ndarray
    pins: np.ndarray
    smudges_front: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    smudges_back: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def z_front(self) -> float:
        return self.z_back - self.spec.length

    def xray_path_lengths(self, z, source_xy, directions):
        z = np.atleast_1d(np.asarray(z, dtype=np.float64))
        src = np.asarray(source_xy, dtype=np.float64)
        dirs = np.asarray(directions, dtype=np.float64)
        s = self.spec
        rect = _kernels.rect_chords(src, dirs, s.x_min, s.x_max, -s.height, 0.0)
        steel = _kernels.circle_chords(src, dirs, self.pins[:, :2], self.pins[:, 2])
        inside = ((z >= self.z_front) & (z <= self.z_back)).astype(np.float64)[:, None]
        return {"acrylic": inside * np.clip(rect - steel, 0.0, None)[None, :], "steel": inside * steel[None, :]}

    def surface_height(self, x, z):
        x, z = np.broadcast_arrays(np.asarray(x, float), np.asarray(z, float))
        s = self.spec
        inside = (x >= s.x_min) & (x <= s.x_max) & (z >= self.z_front) & (z <= self.z_back)
        return np.where(inside, s.height, 0.0)

    def render_ccd(self, ccd, tick: int, pitch: float, laser) -> np.ndarray:
        """Ray-cast the model as seen by ``ccd`` (a :class:`CCDSpec`) at ``tick``; float grey levels."""
        s = self.spec
        cam = ccd.camera()
        Rt = np.ascontiguousarray(cam.R.T)
        C = np.ascontiguousarray(cam.center_world)
        box = np.array([s.x_min, s.x_max, -s.height, self.z_front, self.z_back])
        grid = np.array([s.dot_x0, s.dot_y0, s.dot_pitch])
        las = np.array([laser.offset_mm, np.tan(laser.tilt_x), np.tan(laser.tilt_y), laser.sigma_mm])
        alb = np.array([s.albedo_face, s.albedo_dot, s.albedo_pin, s.albedo_top, s.albedo_side, s.albedo_belt])
        sen = cam.sensor
        return _kernels.render_block(int(ccd.height), int(ccd.width), int(ccd.supersample), Rt, C, cam.f,
                                     cam.kappa1, sen.dpx, sen.dpy, sen.sx, cam.cx, cam.cy, float(tick * pitch),
                                     box, self.dots_front, self.dots_back, grid, np.ascontiguousarray(self.pins),
                                     np.ascontiguousarray(self.smudges_front, dtype=np.float64),
                                     np.ascontiguousarray(self.smudges_back, dtype=np.float64),
                                     las, alb, float(ccd.ambient), float(ccd.laser_peak))

    def truth(self) -> dict:
        """Actual (imperfect) geometry, for ``truth.json``."""
        return {"z_back": self.z_back, "z_front": self.z_front, "dots_front": self.dots_front.tolist(),
                "dots_back": self.dots_back.tolist(), "pins": self.pins.tolist(),
                "smudges_front": self.smudges_front.tolist(), "smudges_back": self.smudges_back.tolist()}


def realise_model(spec: CalibrationModelSpec, z_back: float, rng: np.random.Generator) -> CalibrationBlock:
    """Manufacture one calibration model from its design: print and drilling errors, missing dots, smudges.

    Parameters
    ----------
    spec : CalibrationModelSpec
    z_back : float
        Scene Z of the back face, mm.
    rng : numpy.random.Generator

    Returns
    -------
    CalibrationBlock
    """
    grid = spec.dot_grid()
    r = spec.dot_diameter / 2.0
    faces = []
    for _ in range(2):
        pos = grid + rng.normal(0.0, spec.print_sigma_mm, grid.shape)
        rad = np.full(grid.shape[:2] + (1,), r)
        missing = rng.random(grid.shape[:2]) < spec.missing_fraction
        rad[missing] = 0.0
        faces.append(np.ascontiguousarray(np.concatenate([pos, rad], axis=-1)))
    pins_nom = np.asarray(spec.pins, dtype=np.float64).reshape(-1, 2)
    pins = pins_nom + rng.normal(0.0, spec.pin_sigma_mm, pins_nom.shape)
    pins = np.column_stack([pins, np.full(len(pins), spec.pin_diameter / 2.0)])
    smudges = []
    for _ in range(2):
        # a speck touching a random dot's rim: it merges with the dot and biases its centroid
        sm = np.zeros((spec.smudges, 3))
        for k in range(spec.smudges):
            j, i = rng.integers(1, spec.n_rows - 1), rng.integers(2, spec.n_cols - 2)
            ang = rng.uniform(0, 2 * np.pi)
            c = grid[j, i] + (r + 0.3) * np.array([np.cos(ang), np.sin(ang)])
            sm[k] = [c[0], c[1], 0.9]
        smudges.append(sm)
    return CalibrationBlock(spec=spec, z_back=float(z_back), dots_front=faces[0], dots_back=faces[1], pins=pins,
                            smudges_front=smudges[0], smudges_back=smudges[1])
