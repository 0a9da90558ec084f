"""Physical generator of backlit walnut fragment images (section 5.2).

No public backlit walnut images exist, so this module renders them from a small
optical model of the rig of fig. 5.2: a fragment lies on a glass stage above a
lit diffusion film and a camera looks down at it.  What the camera records at a
pixel of the fragment is, relative to the bright film around it,

    a(x) = T(x) rim(x) + R(x),

the diffuse **transmittance** T of the fragment (light from the film that
crosses it) plus the light **reflected** by its top surface, R, which is lit by
the light escaping the lighting box around the fragment (fig. 5.2b: the rays
between O-A and O-B); ``rim`` is the loss of transmitted light that the steep
faces at a break refract out of the lens aperture (the dark rim of translucent
objects in bright field).  ``a`` is called the *appearance* (or effective
transmittance) below; it is 1 on the bare film.  The camera then sees
``illumination * B(x) * a(x)``, with B the film's (slightly non-uniform)
brightness, through a lens blur, an optional motion blur, photon and read
noise, and an 8-bit quantiser (:func:`expose`).

Physical model of each subtype (the parameters are in :data:`SUBTYPE_PARAMS`,
each with its physical reason in a comment):

* **light meat**: kernel tissue is oil-rich parenchyma, weakly absorbing and
  moderately scattering; a 2-5 mm thick piece transmits 25-60 % of the light
  (Beer-Lambert ``T = exp(-mu_a t)`` with an effective attenuation ``mu_a`` of
  about 0.1-0.25 / mm), so it is bright.  The kernel is convoluted: its lobes
  are separated by folds ~1-2 mm apart, so the thickness, and with it the
  transmitted light, is modulated in wavy **stripes**.  Edges transmit more
  (a break leaves a blunt edge: the thickness falls over ~1 mm to 35 % of the
  core) but lose light to refraction at the outline.  Sub-surface
  scattering blurs the transmitted pattern by a fraction of the thickness.
* **dark meat**: the same tissue, but thicker (4-7 mm) and covered by the dark,
  tannin-rich pellicle (seed coat) on both faces, an extra optical density of
  ~1.5-2.3; its mean grey is about that of a shell (5.5.3: their histograms
  overlap), yet its stripes survive because the fold modulation acts
  multiplicatively on what gets through.
* **shell, outer surface up**: lignified sclerenchyma, optically thick and
  strongly scattering (effective attenuation ~0.9-1.5 / mm over 1.0-2.4 mm), so
  little light crosses it, and what does is diffused over a distance comparable
  to the thickness: the strong corrugation of the black-walnut shell's outer
  surface (thickness variations of tens of percent) is blurred away.  The outer
  surface is dark brown (albedo ~0.03-0.07): dark, little texture.
* **shell, inner surface up**: same transmission, but the pale inner surface
  (albedo ~0.25-0.5) reflects the light around the stage: lighter, with an
  intensity variation from the shading of the inner relief (the smooth chambers
  and the septum ridge, isotropic blobs 2-6 mm across), plus, increasingly with
  ``difficulty``, the faint imprint of the kernel's folds, the reason "some
  shells' inner surfaces have similar patterns to meat" (5.2).  Ring-like
  lighting from all azimuths makes the shading depend mostly on the slope.

Shapes: a fragment's outline is a random star-shaped curve (low-order Fourier
lobes for the irregular break, high orders for jagged shell edges), elongated,
rotated by a uniform random angle.  ``size_mm`` is the diameter of the circle
of equal area; the default draws it uniformly in [5, 25] mm (5.5.4; chapter 7:
smaller fragments on request).  Resolution: 0.2 mm per pixel (5.5.4).

Conventions: images are ``(rows, cols)`` arrays, pixel origin at the centre of
the top-left pixel (docs/conventions.md); the belt/motion direction of
:func:`expose`'s motion blur is along rows (axis 0), as on a line-scan conveyor
whose lines are rows.

Nothing here is tuned to reproduce the dissertation's tables; see docs/walnut.md
for what the protocol gives on these images.

This is one module, longer than the others with this account of the physics,
because it is one versioned unit: the subtype parameters, the appearance model,
the exposure and the seeded enumeration of a dataset are set jointly (the
exposure decides what an appearance becomes in grey levels), and
:data:`GENERATOR_VERSION`, stored in every dataset's sidecar, and the cache key
of the default sorter model (``foodvision.sorter.training``, which hashes this
file) both version them together.

References
----------
The specification: the dissertation (docs/spec-notes.md), section 5.2 and chapter 7.
Farrell, T. J., Patterson, M. S., Wilson, B. (1992). A diffusion theory model of
spatially resolved, steady-state diffuse reflectance for the noninvasive
determination of tissue optical properties in vivo. Med. Phys. 19(4), 879-888,
doi:10.1118/1.596777 (diffusion blur of light crossing a turbid slab).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from foodvision._validation import check_positive
from foodvision.walnut.labels import LABEL_OF_SUBTYPE, SUBTYPES  # the dataset format's types (re-exported)

__all__ = [
    "SUBTYPES", "LABEL_OF_SUBTYPE", "DEFAULT_COUNTS", "GENERATOR_VERSION", "SUBTYPE_PARAMS",
    "CameraModel", "fragment_transmittance", "backlight_field", "expose", "render_fragment",
    "generate_fragments",
]

#: Version of the generator; stored in every dataset's JSON sidecar.
GENERATOR_VERSION = "1.1"


#: Default composition, table 5.1 / section 5.5: 213 + 217 meat, 212 + 209 shells.
DEFAULT_COUNTS: dict[str, int] = {"light_meat": 213, "dark_meat": 217, "shell_inner": 212, "shell_outer": 209}

# Each parameter is a (low, high) uniform range drawn per fragment, unless noted.
SUBTYPE_PARAMS: dict[str, dict[str, Any]] = {
    "light_meat": {
        "thickness_mm": (2.0, 5.0),        # kernel lobes are a few mm thick
        "mu_a_per_mm": (0.10, 0.25),        # weakly absorbing oily parenchyma -> T ~ 0.25-0.8
        "pellicle_od": (0.05, 0.35),        # thin, pale seed coat of light meat
        "edge_taper_mm": (0.6, 1.4),        # thickness falls towards the blunt edge over ~1 mm
        "fold_period_mm": (1.0, 2.0),       # spacing of the kernel's folds (striped texture)
        "fold_depth": (0.25, 0.45),         # relative thickness modulation by the folds
        "fold_warp_rad": (4.0, 9.0),        # waviness of the folds (phase warp amplitude)
        "lump_rel": (0.08, 0.18),           # slow thickness variation of the lobes
        "scatter_blur_frac": (0.05, 0.12),  # sub-surface diffusion blur, fraction of thickness
        "albedo": (0.04, 0.10),             # top-surface reflection is small next to transmission
        "jagged": 0.01,                     # break of soft tissue: smooth outline
    },
    "dark_meat": {
        "thickness_mm": (4.0, 7.0),         # thicker pieces (5.5.3: "relatively thicker")
        "mu_a_per_mm": (0.14, 0.28),
        "pellicle_od": (1.5, 2.3),          # dark tannin-rich pellicle: mean grey as dark as shell
        "edge_taper_mm": (0.8, 1.8),
        "fold_period_mm": (1.0, 2.0),
        "fold_depth": (0.2, 0.4),
        "fold_warp_rad": (4.0, 9.0),
        "lump_rel": (0.08, 0.18),
        "scatter_blur_frac": (0.05, 0.12),
        "albedo": (0.03, 0.07),             # dark brown surface
        "jagged": 0.01,
    },
    "shell_outer": {
        "thickness_mm": (1.0, 2.4),         # black-walnut shell wall
        "mu_a_per_mm": (0.9, 1.5),          # lignified, strongly attenuating -> T ~ 0.03-0.4
        "corrugation_rel": (0.2, 0.4),      # deep ridges of the outer surface (thickness variation)
        "corrugation_mm": (1.5, 3.5),       # their spacing
        "edge_taper_mm": (0.05, 0.2),       # a broken plate: full thickness up to the edge
        "scatter_blur_frac": (0.5, 0.9),    # optically thick: diffusion blur ~ thickness
        "albedo": (0.03, 0.07),             # dark brown outer surface
        "relief_slope": (0.15, 0.35),       # slopes of the corrugated outer relief (shading)
        "relief_mm": (1.5, 3.5),
        "grain_rel": (0.02, 0.05),          # fine sclereid grain of the reflectance
        "imprint": 0.0,
        "jagged": 0.015,                    # brittle break: jagged outline
    },
    "shell_inner": {
        "thickness_mm": (1.0, 2.4),
        "mu_a_per_mm": (0.9, 1.5),
        "corrugation_rel": (0.2, 0.4),
        "corrugation_mm": (1.5, 3.5),
        "edge_taper_mm": (0.05, 0.2),
        "scatter_blur_frac": (0.5, 0.9),
        "albedo": (0.25, 0.50),             # pale, smooth inner surface reflects the stage light
        "relief_slope": (0.3, 0.7),         # chambers and septum ridge of the inner relief
        "relief_mm": (2.0, 6.0),
        "grain_rel": (0.02, 0.05),
        "imprint": 0.06,                    # relative shading of the kernel-fold imprint at difficulty 1
        "jagged": 0.015,
    },
}

#: Thickness at the outline relative to the core (a broken piece has a blunt edge).
EDGE_THICKNESS_REL = 0.35
#: Fraction of the transmitted light the steep faces at the outline refract away ...
RIM_LOSS = 0.45
#: ... over this distance from the outline, mm.
RIM_MM = 0.3

#: Light reaching the fragment's top surface, relative to the backlight seen through the film.
AMBIENT_RELATIVE = 0.45


@dataclass(frozen=True)
class CameraModel:
    """Film, lens and sensor of the backlight rig.

    Parameters
    ----------
    background_dn : float
        Grey level of the bare diffusion film at ``illumination=1`` (8-bit DN),
        set below saturation as one would expose a backlit scene.
    nonuniformity : float
        Relative std of the film's slow brightness variation (lamp geometry,
        film thickness): a few percent.
    film_grain : float
        Relative std of the film's fine static grain.
    lens_sigma_px : float
        Gaussian std of the lens point-spread function, pixels (a good lens at
        0.2 mm/px: under one pixel).
    full_well_dn : float
        Conversion gain, photo-electrons per DN (shot noise: variance in DN^2 =
        DN / full_well_dn); a 2008-era CCD with ~10 ke- full well at 255 DN
        gives ~40 e-/DN.
    read_noise_dn : float
        Read noise std in DN.
    """

    background_dn: float = 225.0
    nonuniformity: float = 0.025
    film_grain: float = 0.006
    lens_sigma_px: float = 0.6
    full_well_dn: float = 40.0
    read_noise_dn: float = 0.8


DEFAULT_CAMERA = CameraModel()


# ----------------------------------------------------------------------------- helpers
def _check_rng(rng: Any) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer, np.random.SeedSequence)):
        return np.random.default_rng(rng)
    raise TypeError(f"rng must be a numpy Generator, a SeedSequence, an int seed or None, got {type(rng).__name__}")


def _check_subtype(subtype: Any) -> str:
    if subtype not in SUBTYPES:
        raise ValueError(f"subtype must be one of {SUBTYPES}, got {subtype!r}")
    return str(subtype)


def _u(rng: np.random.Generator, lohi: tuple[float, float]) -> float:
    return float(rng.uniform(lohi[0], lohi[1]))


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], sigma_px: float) -> np.ndarray:
    """Gaussian random field of unit std and correlation length ``sigma_px``.

    For wide correlation the noise is drawn on a coarser grid and upsampled
    (bicubic), which is equivalent up to the interpolation and much faster.
    """
    h, w = shape
    factor = max(1, int(sigma_px / 2.5))
    hs, ws = max(2, -(-h // factor) + 2), max(2, -(-w // factor) + 2)
    noise = rng.standard_normal((hs, ws)).astype(np.float32)
    s = sigma_px / factor
    if s > 0.3:
        noise = cv2.GaussianBlur(noise, (0, 0), sigmaX=s, sigmaY=s, borderType=cv2.BORDER_REFLECT)
    if factor > 1:
        noise = cv2.resize(noise, (ws * factor, hs * factor), interpolation=cv2.INTER_CUBIC)
    field_ = noise[factor:factor + h, factor:factor + w] if factor > 1 else noise[:h, :w]
    sd = float(field_.std())
    return (field_ - field_.mean()) / (sd if sd > 0 else 1.0)


def _masked_blur(img: np.ndarray, mask: np.ndarray, sigma_px: float) -> np.ndarray:
    """Blur of ``img`` over ``mask`` only (normalised convolution): light diffusing
    inside a fragment mixes only with light inside it."""
    if sigma_px <= 0.25:
        return img
    m = mask.astype(np.float32)
    num = _blur(img * m, sigma_px)
    den = _blur(m, sigma_px)
    return np.where(den > 1e-3, num / np.maximum(den, 1e-3), img).astype(np.float32)


def _blur(img: np.ndarray, sigma_px: float) -> np.ndarray:
    if sigma_px <= 0.25:
        return img
    return cv2.GaussianBlur(img, (0, 0), sigmaX=sigma_px, sigmaY=sigma_px, borderType=cv2.BORDER_REFLECT)


def _outline_mask(rng: np.random.Generator, size_px: float, jagged: float, canvas: int | None,
                  margin_px: int) -> tuple[np.ndarray, float]:
    """Random star-shaped outline of equal-area diameter ``size_px``, random rotation."""
    n_low = 7
    k_low = np.arange(2, 2 + n_low)
    a_low = rng.normal(0.0, 0.16, n_low) / k_low ** 0.9
    ph_low = rng.uniform(0, 2 * np.pi, n_low)
    k_hi = np.arange(9, 30)
    a_hi = rng.normal(0.0, jagged, k_hi.size) / (k_hi / 9.0)
    ph_hi = rng.uniform(0, 2 * np.pi, k_hi.size)
    aspect = float(rng.uniform(1.0, 1.8))          # fragments are often elongated
    rot = float(rng.uniform(0, 2 * np.pi))          # random rotation on the stage

    th = np.linspace(0, 2 * np.pi, 1441)
    r_lut = 1.0 + (a_low[:, None] * np.cos(k_low[:, None] * th + ph_low[:, None])).sum(0)
    r_lut += (a_hi[:, None] * np.cos(k_hi[:, None] * th + ph_hi[:, None])).sum(0)
    r_lut = np.clip(r_lut, 0.35, None)
    unit_area = 0.5 * float(np.mean(r_lut[:-1] ** 2)) * 2 * np.pi  # polar area for R = 1
    R = 0.5 * size_px * math.sqrt(math.pi / unit_area)          # equal-area diameter = size_px
    extent = R * float(r_lut.max()) * math.sqrt(aspect)
    side = canvas if canvas is not None else int(math.ceil(2 * extent)) + 2 * margin_px
    side = max(side, 16)
    c = (side - 1) / 2.0
    yy, xx = np.mgrid[0:side, 0:side].astype(np.float64)
    x, y = xx - c, yy - c
    xr = (np.cos(rot) * x + np.sin(rot) * y) / math.sqrt(aspect)
    yr = (-np.sin(rot) * x + np.cos(rot) * y) * math.sqrt(aspect)
    rho = np.hypot(xr, yr)
    theta = np.arctan2(yr, xr)
    mask = rho <= R * np.interp(theta % (2 * np.pi), th, r_lut)
    return mask, rot


def _relief_shading(rng: np.random.Generator, shape: tuple[int, int], scale_px: float, slope: float,
                    imprint: float, fold_period_px: float) -> np.ndarray:
    """Lambertian shading of a random relief lit by a ring of lamps, mean ~1."""
    h = _smooth_field(rng, shape, scale_px) * (slope * scale_px)
    gy, gx = np.gradient(h)
    # ring light at elevation ~40 deg from all azimuths with one brighter side
    el = math.radians(40.0)
    az = rng.uniform(0, 2 * np.pi)
    directional = 0.35
    n_norm = np.sqrt(1 + gx ** 2 + gy ** 2)
    # averaged over azimuth, n.l = sin(el)/|n|; the brighter side adds a directional term
    shade = math.sin(el) / n_norm
    shade = shade + directional * math.cos(el) * (-(gx * math.cos(az) + gy * math.sin(az))) / n_norm
    shade = shade / math.sin(el)
    if imprint > 0:
        ph = _fold_phase(rng, shape, fold_period_px, _u(rng, (4.0, 9.0)))
        shade = shade * (1.0 + imprint * np.cos(ph))
    return np.clip(shade, 0.05, None).astype(np.float32)


def _fold_phase(rng: np.random.Generator, shape: tuple[int, int], period_px: float, warp_rad: float) -> np.ndarray:
    """Phase of wavy fold stripes: a plane wave of random direction, warped by a smooth field."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
    d = rng.uniform(0, np.pi)
    warp = _smooth_field(rng, shape, 2.5 * period_px) * warp_rad
    return (2 * np.pi / period_px) * (np.cos(d) * xx + np.sin(d) * yy) + warp


# ----------------------------------------------------------------------------- public API
def fragment_transmittance(rng: Any, subtype: str, size_mm: float | None = None, mm_per_px: float = 0.2,
                           difficulty: float = 1.0, *, canvas: int | None = None, margin_px: int = 8,
                           return_info: bool = False):
    """Appearance of one fragment relative to the backlight, and its mask.

    Parameters
    ----------
    rng : numpy.random.Generator or int or None
        Source of randomness (an int is a seed).
    subtype : {"light_meat", "dark_meat", "shell_inner", "shell_outer"}
        Sample type (table 5.1).
    size_mm : float, optional
        Diameter of the circle of equal area, mm.  None draws it uniformly in
        [5, 25] mm (5.5.4).  Any positive size is accepted (chapter 7 asks for
        fragments below 5 mm).
    mm_per_px : float
        Resolution, mm per pixel (0.2 in 5.5.4).
    difficulty : float
        >= 0; 1 is the nominal physics.  It scales the confusers: the fold
        contrast of meat is divided by ``1 + 0.5 (difficulty - 1)`` (clipped),
        and the kernel-fold imprint and relief of inner shells are multiplied
        by ``difficulty``; 0 gives the easiest images.
    canvas : int, optional
        Side of the square output in pixels (default: the fragment's extent
        plus ``margin_px`` on each side).  A fragment larger than the canvas is
        clipped.
    margin_px : int
        Bare film around the fragment when ``canvas`` is None.
    return_info : bool
        Also return a dict of the drawn physical parameters.

    Returns
    -------
    appearance : ndarray of float32, shape (S, S), values in [0, 1]
        Radiance relative to the bare film: transmitted plus reflected light;
        exactly 1 outside the fragment.  Multiply a backlight by it and pass it
        to :func:`expose` to get a camera image.
    mask : ndarray of bool, shape (S, S)
        The fragment's true footprint.
    info : dict
        Only with ``return_info``.

    Notes
    -----
    The model and the reason of every parameter are in the module docstring
    and :data:`SUBTYPE_PARAMS`.  Transmission ``T = exp(-(mu_a t + od))`` with
    thickness ``t(x)`` (mm) and pellicle optical density ``od``, blurred by the
    diffusion length; reflection ``R = albedo * AMBIENT_RELATIVE * shading``.

    References
    ----------
    Farrell et al. (1992), doi:10.1118/1.596777.
    """
    rng = _check_rng(rng)
    subtype = _check_subtype(subtype)
    mm_per_px = check_positive(mm_per_px, "mm_per_px")
    difficulty = check_positive(difficulty, "difficulty", strict=False)
    if size_mm is None:
        size_mm = float(rng.uniform(5.0, 25.0))
    size_mm = check_positive(size_mm, "size_mm")
    if canvas is not None and (int(canvas) != canvas or canvas < 16):
        raise ValueError(f"canvas must be an integer >= 16 pixels or None, got {canvas!r}")
    p = SUBTYPE_PARAMS[subtype]
    size_px = size_mm / mm_per_px
    mask, rot = _outline_mask(rng, size_px, p["jagged"], None if canvas is None else int(canvas), int(margin_px))
    shape = mask.shape
    dist_px = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    dist_mm = dist_px * mm_per_px
    t0 = _u(rng, p["thickness_mm"])
    # a small fragment cannot be thicker than about its width
    t0 = min(t0, max(0.5, 0.6 * size_mm))
    taper = _u(rng, p["edge_taper_mm"])
    # a break leaves a blunt edge: the thickness falls towards the outline only to
    # EDGE_THICKNESS_REL of the core, not to zero
    profile = EDGE_THICKNESS_REL + (1.0 - EDGE_THICKNESS_REL) * (1.0 - np.exp(-dist_mm / taper))
    # the steep faces at the outline refract the transmitted light out of the lens
    # aperture (the dark rim of translucent objects in bright-field): a loss over ~RIM_MM
    rim = 1.0 - RIM_LOSS * np.exp(-dist_mm / RIM_MM)
    mu = _u(rng, p["mu_a_per_mm"])
    info: dict[str, Any] = {"subtype": subtype, "size_mm": size_mm, "rotation_rad": rot, "thickness_mm": t0,
                            "mu_a_per_mm": mu}
    if subtype in ("light_meat", "dark_meat"):
        period_px = _u(rng, p["fold_period_mm"]) / mm_per_px
        depth = _u(rng, p["fold_depth"]) / max(0.5, 1.0 + 0.5 * (difficulty - 1.0))
        ph = _fold_phase(rng, shape, period_px, _u(rng, p["fold_warp_rad"]))
        c = np.cos(ph)
        folds = np.sign(c) * np.abs(c) ** 0.6      # fold walls: flat-topped lobes, narrow grooves
        lump = _u(rng, p["lump_rel"])
        lumps = np.exp(_smooth_field(rng, shape, 4.0 / mm_per_px) * lump - 0.5 * lump ** 2)
        # folds and lumps modulate the thickness multiplicatively: it never reaches zero
        t = t0 * profile * (1.0 + depth * folds) * lumps
        od = _u(rng, p["pellicle_od"]) * profile   # the pellicle thins out at the broken edge
        trans = np.exp(-(mu * np.clip(t, 0, None) + od)).astype(np.float32)
        blur = _u(rng, p["scatter_blur_frac"]) * t0 / mm_per_px
        trans = _masked_blur(trans, mask, blur)
        shade = _relief_shading(rng, shape, 2.0 / mm_per_px, 0.2, 0.0, period_px)
        refl = _u(rng, p["albedo"]) * AMBIENT_RELATIVE * shade
        info.update(fold_period_px=period_px, fold_depth=depth, scatter_blur_px=blur)
    else:
        corr = _smooth_field(rng, shape, _u(rng, p["corrugation_mm"]) / mm_per_px)
        rel = _u(rng, p["corrugation_rel"])
        # log-normal corrugation (mean 1, std ~rel): a shell wall is never pierced
        t = t0 * profile * np.exp(rel * corr - 0.5 * rel ** 2)
        trans = np.exp(-mu * np.clip(t, 0, None)).astype(np.float32)
        blur = _u(rng, p["scatter_blur_frac"]) * t0 / mm_per_px
        trans = _masked_blur(trans, mask, blur)
        slope = _u(rng, p["relief_slope"]) * (difficulty if subtype == "shell_inner" else 1.0)
        imprint = p["imprint"] * difficulty
        # the kernel's folds leave a coarser, softened imprint on the inner wall
        fold_px = 1.5 * _u(rng, SUBTYPE_PARAMS["light_meat"]["fold_period_mm"]) / mm_per_px
        shade = _relief_shading(rng, shape, _u(rng, p["relief_mm"]) / mm_per_px, slope, imprint, fold_px)
        grain = 1.0 + _u(rng, p["grain_rel"]) * _smooth_field(rng, shape, 0.7)
        refl = _u(rng, p["albedo"]) * AMBIENT_RELATIVE * shade * grain
        info.update(scatter_blur_px=blur, relief_slope=slope, imprint=imprint)
    app = np.clip(trans * rim + refl, 0.0, 1.0).astype(np.float32)
    app[~mask] = 1.0
    if return_info:
        return app, mask, info
    return app, mask


def backlight_field(rng: Any, shape: tuple[int, int], camera: CameraModel = DEFAULT_CAMERA) -> np.ndarray:
    """Brightness of the bare diffusion film, DN at illumination 1.

    A smooth random variation (std ``camera.nonuniformity``) plus a faint
    fine grain (``camera.film_grain``) around ``camera.background_dn``.

    Parameters
    ----------
    rng : numpy.random.Generator or int or None
    shape : (int, int)
        Rows, cols.
    camera : CameraModel

    Returns
    -------
    ndarray of float32, shape ``shape``
    """
    rng = _check_rng(rng)
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"shape must be (rows, cols) with both >= 1, got {shape!r}")
    shape = (int(shape[0]), int(shape[1]))
    slow = _smooth_field(rng, shape, max(shape) / 3.0) * camera.nonuniformity
    grain = _smooth_field(rng, shape, 0.8) * camera.film_grain
    return (camera.background_dn * (1.0 + slow + grain)).astype(np.float32)


def expose(appearance: np.ndarray, rng: Any, *, background: np.ndarray | float | None = None,
           illumination: float = 1.0, motion_blur_px: float = 0.0,
           camera: CameraModel = DEFAULT_CAMERA) -> np.ndarray:
    """Camera image of a scene of relative radiance ``appearance`` on the backlight.

    Parameters
    ----------
    appearance : ndarray, shape (H, W)
        Relative radiance in [0, 1] (1 = bare film), e.g. from
        :func:`fragment_transmittance` or a belt composed of many fragments.
    rng : numpy.random.Generator or int or None
        Noise source.
    background : ndarray or float, optional
        Film brightness in DN, broadcastable to (H, W) (a line camera passes a
        (1, W) profile); default :func:`backlight_field`.
    illumination : float
        Lamp level relative to nominal (chapter 7: illumination intensity).
    motion_blur_px : float
        Length, in pixels along axis 0 (rows = belt travel), of the box blur
        the belt's motion during one exposure causes (chapter 7).  Fractional
        lengths are exact (end taps weighted).
    camera : CameraModel

    Returns
    -------
    ndarray of uint8, shape (H, W)
        Lens blur, motion blur, shot and read noise, rounding and clipping to
        8 bits, in that physical order.
    """
    rng = _check_rng(rng)
    app = np.asarray(appearance, dtype=np.float32)
    if app.ndim != 2:
        raise ValueError(f"appearance must be a 2-D array, got shape {app.shape}")
    illumination = check_positive(illumination, "illumination")
    motion_blur_px = check_positive(motion_blur_px, "motion_blur_px", strict=False)
    if background is None:
        background = backlight_field(rng, app.shape, camera)
    radiance = app * np.asarray(background, dtype=np.float32) * np.float32(illumination)
    radiance = np.ascontiguousarray(np.broadcast_to(radiance, app.shape), dtype=np.float32)
    radiance = _blur(radiance, camera.lens_sigma_px)
    if motion_blur_px > 1.0:
        n = int(math.floor(motion_blur_px))
        frac = motion_blur_px - n
        k = np.ones(n + (1 if frac > 0 else 0) + (1 if n % 2 == 0 and frac == 0 else 0), np.float32)
        if frac > 0:
            k[-1] = frac
        if n % 2 == 0 and frac == 0:   # even length: split one tap over both ends, keep centred
            k[0] = k[-1] = 0.5
        k = (k / k.sum()).reshape(-1, 1)
        radiance = cv2.filter2D(radiance, -1, k, borderType=cv2.BORDER_REFLECT)
    electrons = np.clip(radiance, 0, None) * camera.full_well_dn
    dn = rng.poisson(electrons).astype(np.float32) / camera.full_well_dn
    dn += rng.standard_normal(dn.shape).astype(np.float32) * camera.read_noise_dn
    return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def render_fragment(rng: Any, subtype: str, size_mm: float | None = None, mm_per_px: float = 0.2,
                    difficulty: float = 1.0, illumination: float = 1.0, motion_blur_px: float = 0.0, *,
                    camera: CameraModel = DEFAULT_CAMERA, canvas: int | None = None, margin_px: int = 8,
                    return_info: bool = False):
    """Backlit 8-bit image of one walnut fragment on the diffusion film.

    Parameters
    ----------
    rng, subtype, size_mm, mm_per_px, difficulty, canvas, margin_px
        As in :func:`fragment_transmittance`.
    illumination, motion_blur_px, camera
        As in :func:`expose`.
    return_info : bool
        Also return the drawn physical parameters.

    Returns
    -------
    image : ndarray of uint8, shape (S, S)
    mask : ndarray of bool, shape (S, S)
        True footprint (simulator truth; pipelines segment the image instead).
    info : dict, only with ``return_info``

    Examples
    --------
    >>> import numpy as np
    >>> img, mask = render_fragment(np.random.default_rng(0), "dark_meat", size_mm=15)
    >>> img.dtype, img.shape == mask.shape
    (dtype('uint8'), True)
    """
    rng = _check_rng(rng)
    app, mask, info = fragment_transmittance(rng, subtype, size_mm, mm_per_px, difficulty, canvas=canvas,
                                             margin_px=margin_px, return_info=True)
    img = expose(app, rng, illumination=illumination, motion_blur_px=motion_blur_px, camera=camera)
    if return_info:
        info.update(illumination=float(illumination), motion_blur_px=float(motion_blur_px))
        return img, mask, info
    return img, mask


@dataclass(frozen=True)
class GeneratorConfig:
    """Parameters of a synthetic dataset (stored in its JSON sidecar); immutable.

    Derive a variant with :func:`dataclasses.replace`; :func:`generate_fragments`
    validates the values.

    Parameters
    ----------
    counts : dict of str to int
        Fragments per subtype (:data:`SUBTYPES`); default :data:`DEFAULT_COUNTS`
        (table 5.1's composition).
    mm_per_px : float
        Pixel size, mm (0.2).
    difficulty : float
        >= 0; 1 is the nominal physics, larger values strengthen the confusers
        (:func:`fragment_transmittance`).
    min_size_mm, max_size_mm : float
        Range (mm) of the equal-area diameter, drawn uniformly per fragment (5, 25).
    illumination : float
        Lamp level relative to nominal (1).
    motion_blur_px : float
        Box-blur length along the belt travel, pixels (0).
    camera : CameraModel
        Film, lens and sensor.
    """

    counts: dict[str, int] = field(default_factory=lambda: dict(DEFAULT_COUNTS))
    mm_per_px: float = 0.2
    difficulty: float = 1.0
    min_size_mm: float = 5.0
    max_size_mm: float = 25.0
    illumination: float = 1.0
    motion_blur_px: float = 0.0
    camera: CameraModel = DEFAULT_CAMERA

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["camera"] = asdict(self.camera)
        return d


def generate_fragments(seed: int | np.random.SeedSequence, config: GeneratorConfig | None = None):
    """Yield ``(index, subtype, image, mask, info)`` for every fragment of a dataset.

    Each fragment has its own child seed of ``seed`` (``SeedSequence.spawn``),
    so fragment i is the same whatever is generated before it.  Subtypes come
    in the order of :data:`SUBTYPES`, ``config.counts[subtype]`` of each.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence
    config : GeneratorConfig, optional

    Yields
    ------
    tuple (int, str, ndarray uint8 (S, S), ndarray bool (S, S), dict)
    """
    config = config or GeneratorConfig()
    for k, v in config.counts.items():
        _check_subtype(k)
        if int(v) != v or v < 0:
            raise ValueError(f"config.counts[{k!r}] must be a non-negative integer, got {v!r}")
    lo, hi = check_positive(config.min_size_mm, "min_size_mm"), check_positive(config.max_size_mm, "max_size_mm")
    if hi < lo:
        raise ValueError(f"max_size_mm ({hi}) must be >= min_size_mm ({lo})")
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    order = [s for s in SUBTYPES for _ in range(int(config.counts.get(s, 0)))]
    for i, (sub, child) in enumerate(zip(order, ss.spawn(len(order)))):
        rng = np.random.default_rng(child)
        size = float(rng.uniform(lo, hi))
        img, mask, info = render_fragment(rng, sub, size, config.mm_per_px, config.difficulty,
                                          config.illumination, config.motion_blur_px, camera=config.camera,
                                          return_info=True)
        yield i, sub, img, mask, info
