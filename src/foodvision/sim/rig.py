"""The rig description: every parameter of the simulated X-ray + laser rig in one file.

A :class:`RigDescription` holds the *true* geometry of the twin (four Tsai CCD
cameras, the X-ray line-scan camera, the laser sheet, the encoder) and the
calibration model (fig. 4.7 of the dissertation).  It round-trips through JSON
(:meth:`RigDescription.to_dict` / :meth:`RigDescription.from_dict`,
:func:`load_rig_description`), so that one file configures the whole twin.

Defaults follow section 4.5.1 of the dissertation: an encoder pulse every 0.4 mm; an
X-ray point source about 700 mm above the belt with a 1280 x 0.4 mm line-scan
detector (Hamamatsu C8750-10FC) 60 mm below it and a small tilt theta; four
Pulnix TM-6740CL CCDs (640 x 480, 7.4 um cells, about 0.25 mm/pixel on the
laser plane), A1, A2 upstream and B1, B2 downstream, each pair covering the
belt with overlap.

Frames: ``docs/conventions.md`` (world Y_w down, belt at Y_w = 0, beam plane
Z_w = 0, belt moving along +Z_w).  The *scene frame* is fixed to the belt and
coincides with the world frame at tick 0: at tick k a scene point (x, y, z)
is at world (x, y, z + k * pitch).

Naming of the model's faces.  A1/A2 look at the laser plane from upstream
(Z_w < 0), B1/B2 from downstream; docs/spec-notes.md binds A to the *front* face and B
to the *back* face, so the front face is the one turned upstream (normal -Z_w)
and the back face the one turned downstream.  With the belt moving +Z_w the
back face leads: it reaches the beam plane first, the front face
``length / pitch`` ticks later.  (Fig. 4.10 of the text calls the leading face
"front"; a camera can only calibrate on a face it sees, so the face a camera
group calibrates on is what we keep.)
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from foodvision.camera.linescan import LineScanCamera
from foodvision.camera.tsai import SensorConstants, TsaiCamera
from foodvision.io.atomic import atomic_write_json
from foodvision.io.jsonfile import read_json
from foodvision.sim.xray_physics import twin_physics

__all__ = ["CCDSpec", "XraySpec", "LaserSpec", "CalibrationModelSpec", "RigDescription", "default_rig",
           "load_rig_description", "CCD_NAMES", "RIG_FORMAT_VERSION"]

RIG_FORMAT_VERSION = 1
CCD_NAMES = ("A1", "A2", "B1", "B2")


def _check_keys(cls: type, d: dict[str, Any], where: str) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise TypeError(f"{where} must be a JSON object, got {type(d).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"{where} has unknown key(s) {unknown}; allowed keys: {sorted(names)}")
    return d


@dataclass
class CCDSpec:
    """One CCD camera of the twin: Tsai's true parameters plus image formation.

    Geometry keys are those of ``calib tsai --json`` (``f`` mm, ``kappa1``
    1/mm^2, ``R`` = R_cam_world, ``T`` = t_cam_world mm, ``cx``, ``cy`` px) plus
    the sensor constants ``ncx``, ``nfx``, ``dx``, ``dy`` (mm), ``sx``.
    ``side`` is ``"upstream"`` (A cameras, calibrated on the front face) or
    ``"downstream"`` (B cameras, back face).  ``blur_sigma_px`` is the optical
    blur (Gaussian, pixels), ``noise_sigma`` the additive read noise (grey
    levels), ``ambient`` the grey level of a white surface under the
    calibration lights, ``laser_peak`` the grey level of the laser stripe on a
    white surface.
    """

    name: str
    side: str
    f: float
    kappa1: float
    R: list
    T: list
    cx: float
    cy: float
    width: int = 640
    height: int = 480
    dx: float = 0.0074
    dy: float = 0.0074
    ncx: float = 640.0
    nfx: float = 640.0
    sx: float = 1.0
    blur_sigma_px: float = 0.8
    noise_sigma: float = 2.0
    ambient: float = 150.0
    laser_peak: float = 120.0
    supersample: int = 3

    def camera(self) -> TsaiCamera:
        """The true :class:`foodvision.camera.TsaiCamera`."""
        sensor = SensorConstants(dx=self.dx, dy=self.dy, ncx=self.ncx, nfx=self.nfx, sx=self.sx)
        return TsaiCamera(sensor, self.f, self.kappa1, np.asarray(self.R, float), np.asarray(self.T, float),
                          self.cx, self.cy)

    def truth(self) -> dict[str, Any]:
        """The true parameters in the schema of ``RIG.json`` (keys of ``calib tsai --json``)."""
        d = self.camera().to_dict()
        d.update({"width": self.width, "height": self.height})
        return d

    @property
    def face(self) -> str:
        return "front" if self.side == "upstream" else "back"


@dataclass
class XraySpec:
    """The X-ray source and line-scan detector (section 4.3) and its image formation.

    Geometry keys are those of ``calib linescan --json``: ``f`` (detector px),
    ``u0`` (px), ``theta`` (rad), ``tx``, ty`` (mm), plus ``pixel_mm`` (detector
    pitch) and ``n_pixels``.  The true model is
    ``u = (-f x + u0 s) / s`` with ``x = cos(theta) X + sin(theta) Y + tx``,
    ``s = -sin(theta) X + cos(theta) Y + ty`` (``docs/conventions.md``).

    Image formation: ``i0_photons`` mean detected photons per pixel and line
    without object (Poisson), ``gain_adu`` ADU per photon, ``dark_adu`` the dark
    level, ``gain_spread`` / ``dark_spread`` the relative / absolute per-pixel
    fixed-pattern spread (removed by flat-fielding), ``read_noise_adu`` the electronic noise, ``blur_sigma_px`` the
    scintillator blur, ``slice_mm`` the thickness of the beam slice along Z_w
    that one line integrates (belt travel during a line and detector aperture),
    ``supersample`` rays per detector pixel, ``n_slices`` slices per line (even, so that a
    face exactly in the beam plane covers exactly half the slice),
    ``n_reference_lines`` dark and bright lines averaged into the references.
    ``mu_per_mm`` maps material names to linear attenuation (1/mm) at the
    tube's effective energy for the legacy monochromatic Beer-Lambert model
    (:func:`foodvision.sim.xray_render.beer_lambert`; the default rendering uses the physics below).

    Physics (:mod:`foodvision.sim.xray_physics`, sources in ``docs/physics.md``): a tungsten tube
    (``target``, ``anode_angle_deg``) at ``kvp`` kV and ``tube_current_ma`` mA behind ``window_be_mm``
    of beryllium and ``filter_al_mm`` of aluminium (SpekPy spectrum in ``energy_bin_kev`` bins), a
    ``scintillator`` screen (``"gos"`` or ``"csi"``) of ``scintillator_mm`` at ``scintillator_fill`` of
    its bulk density, ``tdi_stages`` rows integrated per line of ``line_time_ms``, a polyurethane belt
    of ``belt_mm`` in every ray, the source-detector distance ``f * pixel_mm`` of the geometry; Poisson
    statistics per energy bin (``photon_noise="poisson"``; ``"gaussian"`` draws the energy-integrated
    signal from a normal of the same mean and variance).  ``i0_photons`` None (the default): the photons
    per pixel and line follow from these; a number scales the spectrum so that the open beam absorbs that
    many photons per pixel and line (rig files of the hand-set twin keep their photon count).
    """

    f: float
    u0: float
    theta: float
    tx: float
    ty: float
    pixel_mm: float = 0.4
    n_pixels: int = 1280
    i0_photons: float | None = None
    gain_adu: float = 8.0
    dark_adu: float = 600.0
    gain_spread: float = 0.03
    dark_spread: float = 20.0
    read_noise_adu: float = 2.0
    blur_sigma_px: float = 0.6
    slice_mm: float = 0.4
    supersample: int = 3
    n_slices: int = 4
    n_reference_lines: int = 32
    mu_per_mm: dict = field(default_factory=lambda: {
        # PMMA and iron at ~45 keV effective energy (NIST XCOM, doi:10.18434/T48G6X):
        # PMMA mu/rho ~0.26 cm^2/g * 1.19 g/cm^3; Fe ~2.1 cm^2/g * 7.87 g/cm^3.
        "acrylic": 0.031, "steel": 1.65,
    })
    kvp: float = 80.0
    tube_current_ma: float = 8.0
    line_time_ms: float = 0.952
    anode_angle_deg: float = 20.0
    target: str = "W"
    window_be_mm: float = 1.0
    filter_al_mm: float = 1.0
    energy_bin_kev: float = 4.0
    scintillator: str = "gos"
    scintillator_mm: float = 0.8
    scintillator_fill: float = 1.0
    tdi_stages: int = 1
    belt_mm: float = 2.0
    photon_noise: str = "poisson"

    def physics(self):
        """The twin's :class:`~foodvision.sim.xray_physics.TwinPhysics` of these parameters (cached)."""
        return twin_physics(self)

    def photons_per_pixel_line(self) -> dict:
        """The photon budget per pixel and line (``rig simulate`` reports it; ``docs/physics.md``)."""
        return self.physics().photons()

    def camera(self) -> LineScanCamera:
        """The true :class:`foodvision.camera.LineScanCamera`."""
        return LineScanCamera(self.f, self.u0, self.theta, self.tx, self.ty, pixel_mm=self.pixel_mm)

    def truth(self) -> dict[str, Any]:
        """The true parameters in the schema of ``RIG.json`` (keys of ``calib linescan --json``)."""
        d = self.camera().to_dict()
        d["n_pixels"] = self.n_pixels
        return d

    def source_xy(self) -> np.ndarray:
        """Focal spot (X_w, Y_w), mm: ``-R^T t``."""
        return np.asarray(self.truth()["source_xy"])

    def ray_directions(self, u: np.ndarray) -> np.ndarray:
        """Unit world directions (N, 2) of the rays from the focal spot through detector coordinates ``u``."""
        u = np.asarray(u, dtype=np.float64)
        c, s = math.cos(self.theta), math.sin(self.theta)
        xc = (self.u0 - u) / self.f  # x / s in the camera frame
        # world = R^T (x, s), R = [[c, s], [-s, c]]
        d = np.stack([c * xc - s * 1.0, s * xc + c * 1.0], axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def project(self, xy: np.ndarray) -> np.ndarray:
        """True detector coordinate of world points (N, 2) in the beam plane."""
        xy = np.asarray(xy, dtype=np.float64)
        c, s = math.cos(self.theta), math.sin(self.theta)
        x = c * xy[:, 0] + s * xy[:, 1] + self.tx
        d = -s * xy[:, 0] + c * xy[:, 1] + self.ty
        return (-self.f * x + self.u0 * d) / d


@dataclass
class LaserSpec:
    """The laser sheet.  Nominally the beam plane Z_w = 0; optionally misaligned.

    The sheet is the plane ``Z_w = offset_mm + tan(tilt_x) * Y_w + tan(tilt_y) * X_w``
    (``tilt_x`` rotates it about the X_w axis, ``tilt_y`` about Y_w).
    ``sigma_mm`` is the Gaussian half-thickness of the sheet.
    """

    offset_mm: float = 0.0
    tilt_x: float = 0.0
    tilt_y: float = 0.0
    sigma_mm: float = 0.25

    def z_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.offset_mm + math.tan(self.tilt_x) * np.asarray(y) + math.tan(self.tilt_y) * np.asarray(x)


@dataclass
class CalibrationModelSpec:
    """The calibration model of fig. 4.7: an acrylic block with printed dots and steel pins.

    The block spans ``x_min..x_max`` across the belt, ``height`` above it
    (Y_w from ``-height`` to 0) and ``length`` along the motion.  Both faces
    carry an ``n_cols x n_rows`` grid of dots of diameter ``dot_diameter`` at
    ``X = dot_x0 + i * dot_pitch``, ``Y = dot_y0 - j * dot_pitch`` (row 0 at the
    top).  Steel pins of diameter ``pin_diameter`` run along Z_w through the
    block at ``pins`` = [[X, Y], ...] (cell centres of the dot grid, so they
    never touch a dot) and end flush with both faces.  The default pins sit in
    every other cell column, at cell rows chosen by a search so that no
    symmetry or shift of the square lattice maps more than 4 of any 7
    consecutive pins onto pins: the pins register the grid unambiguously.

    Manufacturing imperfections of the twin (truth only, never in the
    recording): ``print_sigma_mm`` (dot placement error, per axis),
    ``pin_sigma_mm`` (pin placement error), ``missing_fraction`` (dots not
    printed), ``smudges`` (dark specks per face that may merge with a dot and
    bias its centroid).  ``back_face_start_mm`` is the scene Z of the back
    (leading) face at tick 0, ``start_offset_mm`` a sub-pitch shift of it (0:
    each face lies exactly in the beam plane on one tick).
    """

    x_min: float = -150.0
    x_max: float = 150.0
    height: float = 60.0
    length: float = 14.0
    dot_pitch: float = 10.0
    dot_diameter: float = 4.0
    dot_x0: float = -145.0
    dot_y0: float = -5.0
    n_cols: int = 30
    n_rows: int = 6
    pin_diameter: float = 2.0
    pins: list = field(default_factory=lambda: [
        [-140.0 + 20.0 * i, -10.0 - 10.0 * r] for i, r in
        enumerate([4, 0, 0, 1, 2, 1, 2, 4, 2, 2, 3, 0, 4, 4, 0])])
    print_sigma_mm: float = 0.06
    pin_sigma_mm: float = 0.05
    missing_fraction: float = 0.02
    smudges: int = 1
    back_face_start_mm: float = -6.4
    start_offset_mm: float = 0.0
    albedo_face: float = 0.85
    albedo_dot: float = 0.08
    albedo_pin: float = 0.30
    albedo_top: float = 0.80
    albedo_side: float = 0.60
    albedo_belt: float = 0.15

    def nominal(self) -> dict[str, Any]:
        """The design a user knows (goes into the recording manifest): grid and pin positions."""
        keys = ("x_min", "x_max", "height", "length", "dot_pitch", "dot_diameter", "dot_x0", "dot_y0", "n_cols",
                "n_rows", "pin_diameter", "pins")
        return {k: getattr(self, k) for k in keys}

    def dot_grid(self) -> np.ndarray:
        """Nominal dot centres (n_rows, n_cols, 2): (X_w, Y_w) mm."""
        i = np.arange(self.n_cols)
        j = np.arange(self.n_rows)
        X = self.dot_x0 + i[None, :] * self.dot_pitch
        Y = self.dot_y0 - j[:, None] * self.dot_pitch
        return np.stack(np.broadcast_arrays(X, Y), axis=-1).astype(np.float64)


@dataclass
class RigDescription:
    """Everything the twin needs: cameras, X-ray, laser, encoder, calibration model.

    Attributes
    ----------
    pitch_mm : float
        Belt travel per encoder pulse (0.4 mm, section 4.5.1).
    ccds : dict[str, CCDSpec]
        Keys A1, A2, B1, B2.
    xray : XraySpec
    laser : LaserSpec
    model : CalibrationModelSpec
    n_margin_ticks : int
        Ticks recorded before the model enters and after it leaves the beam.
    belt_x_range : [float, float]
        The belt region across (X_w, mm) that the CCDs must cover.
    belt_height_range : float
        The height range (mm above the belt) of the region of interest.
    """

    ccds: dict
    xray: XraySpec
    laser: LaserSpec = field(default_factory=LaserSpec)
    model: CalibrationModelSpec = field(default_factory=CalibrationModelSpec)
    pitch_mm: float = 0.4
    n_margin_ticks: int = 16
    belt_x_range: list = field(default_factory=lambda: [-145.0, 145.0])
    belt_height_range: float = 55.0

    # ------------------------------------------------------------------ derived
    def face_ticks(self) -> dict[str, float]:
        """Ticks (fractional) at which the back and front faces lie in the beam plane Z_w = 0."""
        zb = self.model.back_face_start_mm + self.model.start_offset_mm
        kb = -zb / self.pitch_mm
        return {"back": kb, "front": kb + self.model.length / self.pitch_mm}

    def n_ticks(self) -> int:
        """Ticks of the calibration pass: margin, the model crossing the beam, margin."""
        ft = self.face_ticks()
        return int(math.ceil(ft["front"])) + self.n_margin_ticks + 1

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        d = {"format": "foodvision-rig-description", "format_version": RIG_FORMAT_VERSION,
             "pitch_mm": self.pitch_mm, "n_margin_ticks": self.n_margin_ticks,
             "belt_x_range": list(self.belt_x_range), "belt_height_range": self.belt_height_range,
             "ccds": {k: asdict(v) for k, v in self.ccds.items()},
             "xray": asdict(self.xray), "laser": asdict(self.laser), "model": asdict(self.model)}
        return json.loads(json.dumps(d, default=lambda o: np.asarray(o).tolist()))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RigDescription:
        """Build from :meth:`to_dict` output; unknown or missing keys raise naming the key."""
        if not isinstance(d, dict):
            raise TypeError(f"rig description must be a JSON object, got {type(d).__name__}")
        d = dict(d)
        fmt = d.pop("format", "foodvision-rig-description")
        if fmt != "foodvision-rig-description":
            raise ValueError(f"rig description 'format' must be 'foodvision-rig-description', got {fmt!r}")
        ver = d.pop("format_version", RIG_FORMAT_VERSION)
        if ver != RIG_FORMAT_VERSION:
            raise ValueError(f"rig description format_version {ver} is not supported (expected {RIG_FORMAT_VERSION})")
        for k in ("ccds", "xray"):
            if k not in d:
                raise KeyError(f"rig description lacks '{k}'")
        ccds = {}
        for name, c in d.pop("ccds").items():
            ccds[name] = CCDSpec(**_check_keys(CCDSpec, c, f"ccds.{name}"))
            if ccds[name].side not in ("upstream", "downstream"):
                raise ValueError(f"ccds.{name}.side must be 'upstream' or 'downstream', got {ccds[name].side!r}")
        missing = [n for n in CCD_NAMES if n not in ccds]
        if missing:
            raise ValueError(f"rig description ccds lacks camera(s) {missing}; expected {list(CCD_NAMES)}")
        xray = XraySpec(**_check_keys(XraySpec, d.pop("xray"), "xray"))
        laser = LaserSpec(**_check_keys(LaserSpec, d.pop("laser", {}), "laser"))
        model = CalibrationModelSpec(**_check_keys(CalibrationModelSpec, d.pop("model", {}), "model"))
        _check_keys(cls, d, "rig description")
        rig = cls(ccds=ccds, xray=xray, laser=laser, model=model, **d)
        for c in rig.ccds.values():
            c.camera()  # validates R, f, ...
        return rig

    def save(self, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
        """Write the description as JSON (atomically)."""
        return atomic_write_json(path, self.to_dict(), overwrite=overwrite)

    def public(self) -> dict[str, Any]:
        """What a real line knows without calibrating (goes into the recording manifest).

        Sensor constants and image sizes of the CCDs, which face each camera
        calibrates on, the detector's pixel count and pitch, the encoder pitch,
        the nominal principal points (image centres).  No true pose, focal
        length or distortion.
        """
        ccds = {n: {"side": c.side, "face": c.face, "width": c.width, "height": c.height, "dx": c.dx, "dy": c.dy,
                    "ncx": c.ncx, "nfx": c.nfx, "sx": c.sx, "cx0": (c.width - 1) / 2.0, "cy0": (c.height - 1) / 2.0}
                for n, c in self.ccds.items()}
        return {"pitch_mm": self.pitch_mm, "ccds": ccds,
                "xray": {"n_pixels": self.xray.n_pixels, "pixel_mm": self.xray.pixel_mm},
                "belt_x_range": list(self.belt_x_range), "belt_height_range": self.belt_height_range}

    def truth(self) -> dict[str, Any]:
        """True parameters in the schema shared with ``RIG.json`` (plus ``laser``)."""
        return {"ccd": {n: c.truth() for n, c in self.ccds.items()}, "xray": self.xray.truth(),
                "laser": asdict(self.laser), "pitch_mm": self.pitch_mm}


def _ccd_from_pose(name: str, side: str, eye, target, roll_deg: float, f: float, kappa1: float,
                   cx: float, cy: float) -> CCDSpec:
    sensor = SensorConstants(dx=0.0074, dy=0.0074, ncx=640, nfx=640)
    eye = np.asarray(eye, float)
    target = np.asarray(target, float)
    cam = TsaiCamera.look_at(sensor, f, kappa1, eye, target, [0.0, -1.0, 0.0], cx, cy)
    # roll about the optical axis
    a = math.radians(roll_deg)
    Rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    R = Rz @ cam.R
    T = -R @ eye
    return CCDSpec(name=name, side=side, f=f, kappa1=kappa1, R=R.tolist(), T=T.tolist(), cx=cx, cy=cy)


def default_rig() -> RigDescription:
    """The default twin: the rig of section 4.5.1 with the poses and intrinsics below.

    CCDs about 330 mm from their view point on the laser plane, 41 degrees off
    its normal, f = 10 mm (0.25 mm/pixel across), kappa1 ~ 2e-3 1/mm^2 (a few
    pixels of barrel distortion at the corners), principal points a few pixels
    off centre, small rolls.  The source 700 mm above the belt, the detector
    60 mm below it (f' = 760 / 0.4 = 1900 px), theta = 0.6 degrees.
    """
    ccds = {
        "A1": _ccd_from_pose("A1", "upstream", [-72.0, -248.0, -250.0], [-70.0, -28.0, 0.0], 1.2, 10.0, 2.2e-3,
                             323.6, 236.2),
        "A2": _ccd_from_pose("A2", "upstream", [71.0, -252.0, -247.0], [70.0, -30.0, 0.0], -0.8, 10.2, 1.8e-3,
                             317.1, 242.5),
        "B1": _ccd_from_pose("B1", "downstream", [-69.0, -250.0, 252.0], [-70.0, -31.0, 0.0], -1.5, 9.9, 2.5e-3,
                             321.0, 238.4),
        "B2": _ccd_from_pose("B2", "downstream", [73.0, -246.0, 249.0], [71.0, -29.0, 0.0], 0.7, 10.1, 2.0e-3,
                             316.3, 241.0),
    }
    theta = math.radians(0.6)
    src = np.array([2.5, -700.0])
    c, s = math.cos(theta), math.sin(theta)
    Rm = np.array([[c, s], [-s, c]])
    t = -Rm @ src
    sdd = 760.0
    xray = XraySpec(f=sdd / 0.4, u0=641.7, theta=theta, tx=float(t[0]), ty=float(t[1]))
    return RigDescription(ccds=ccds, xray=xray)


def load_rig_description(path: str | os.PathLike) -> RigDescription:
    """Read a rig description JSON file written by :meth:`RigDescription.save`."""
    return RigDescription.from_dict(read_json(path, "rig description"))
