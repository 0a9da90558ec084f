"""Poultry fillet phantoms with embedded foreign bodies, and their pass through the rig twin.

Product model
-------------
A fillet is a smooth, chicken-breast-like height field over the belt: a
tear-drop outline (length L 120-200 mm, width W 60-100 mm), a thickness profile
peaking at about 40 % of its length (maximum H 20-35 mm), a ``(1 - r^2)^p``
cross-section (p 0.75-1: the rim has a finite slope) that falls to zero at the rim, a curved mid-line and a few
percent of smooth random variation (a sum of random plane waves of 25-80 mm
wavelength).  Meat is homogeneous (:mod:`foodvision.sim.materials`, ICRU-44
muscle).  Each fillet lies on the belt in a random pose (yaw in [0, 2 pi),
mirrored or not, lateral offset within the belt region), one after the other
along the belt with a random gap.

Contaminants are ellipsoids at random orientation (uniform on SO(3)) and depth,
fully inside the meat where the local thickness allows:

==========  =====================================  ==========  ===========================
category    kind / material                        size (mm)   shape (axes = size x ...)
==========  =====================================  ==========  ===========================
bone        calcified (fraction 0.75-1.0) or       1-10        rod: 1 x (0.2-0.45) x (0.2-0.45)
            partly calcified (0.4-0.7) cortical
            bone in meat
metal       stainless steel (iron table)           0.5-3       1 x (0.5-1) x (0.5-1)
glass       glass (SiO2, rho 2.5)                  1-5         shard: 1 x (0.4-0.8) x 0.5-1.5 mm
stone       stone (SiO2, rho 2.65)                 2-6         1 x (0.6-1) x (0.5-0.9)
plastic     PET (rho 1.38), close to meat          2-10        flake: 1 x (0.4-0.8) x 0.5-2 mm
==========  =====================================  ==========  ===========================

``size`` is the largest dimension (the full length of the longest axis).

Imaging
-------
X-ray lines: each detector pixel's ray (the true line-scan camera of the rig
description) is marched through the height field (the meat path from the
surface to the belt, eq. 4.33-4.34 for a single-valued surface) and
intersected analytically with every contaminant ellipsoid (3 sub-rays per pixel
and 3 sub-slices per line for the small objects); the transmission is
polychromatic (:func:`foodvision.sim.materials.transmission`, beam hardening),
then Poisson photon noise at ``xray.i0_photons``, scintillator blur, per-pixel
gain and dark fixed pattern, 16-bit ADU, exactly as the rig description's
:class:`~foodvision.sim.rig.XraySpec` says.

Laser stripe: for every CCD the stripe point ``(X, -h, Z_w)`` where the rig's
laser sheet (``rig.laser``; ``Z_w = 0``, the beam plane, by default, or offset
and tilted, ``docs/rig.md``) meets the surface is visible when the segment to
the camera's optical centre stays above the surface (a camera does not see the
far flank: occlusion).  With a misaligned sheet a belt point is on the stripe
at another tick than in the X-ray beam: the registration delay the inspector
must apply (``docs/inspection.md``).  Visible points are projected with the
true Tsai camera; per CCD column the stripe row follows by interpolation.  A
column is imaged as a Gaussian profile (wider on meat, which scatters light
under its surface) with multiplicative speckle (log-normal with the mean and
variance of fully developed speckle averaged over ``speckle_looks`` looks, i.e.
contrast 1/sqrt(looks); Goodman, *Speckle Phenomena in Optics*, 2007) and read
noise.  What the twin records is what a 3-D smart camera outputs: per column
the sub-pixel stripe row (centre of gravity of the thresholded window, the
usual on-sensor estimator) and peak grey level; see ``docs/recording.md``
("Fillet pass").  :func:`render_stripe_windows` gives the raw windows instead
(live source, tests of the pipeline's own estimator).

Data flow: this module only produces data (recording files and a truth file);
the pipeline in :mod:`foodvision.xray` never reads the truth.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numba
import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d, minimum_filter1d
from scipy.spatial.transform import Rotation

from foodvision.sim.materials import Spectrum, mu_linear

__all__ = ["CATEGORIES", "SIZE_RANGES_MM", "Contaminant", "Fillet", "FilletLayout", "make_fillet",
           "make_layout", "simulate_fillets", "render_xray_lines", "render_stripe_rows", "render_stripe_windows",
           "true_path_lengths", "FILLET_FORMAT_VERSION", "StripeOptics"]

FILLET_FORMAT_VERSION = 1

#: Contaminant categories (the keys of ``rig inspect``'s ``detection``).
CATEGORIES = ("bone", "metal", "glass", "stone", "plastic")

#: Size ranges (largest dimension, mm) of each category.
SIZE_RANGES_MM = {"bone": (1.0, 10.0), "metal": (0.5, 3.0), "glass": (1.0, 5.0), "stone": (2.0, 6.0),
                  "plastic": (2.0, 10.0)}

_GRID_MM = 0.5  # height-field grid spacing


# ============================================================================ phantoms
@dataclass
class Contaminant:
    """One foreign body, in scene coordinates (``docs/conventions.md``; mm, Y down).

    Attributes
    ----------
    category : str
        One of :data:`CATEGORIES`.
    material : str
        Material of :mod:`foodvision.sim.materials` (``bone`` for both bone kinds).
    fraction : float
        Volume fraction of ``material`` (the rest is meat): calcification of bone, 1 otherwise.
    size_mm : float
        Largest dimension (mm).
    center : list of 3 float
        (x, y, z) scene mm; ``-y`` is the height above the belt.
    axes : list of 3 float
        Semi-axes (mm).
    rotation : 3 x 3 list
        Columns are the ellipsoid's axes in scene coordinates.
    fillet : int
        Index of the fillet it is in.
    """

    category: str
    material: str
    fraction: float
    size_mm: float
    center: list
    axes: list
    rotation: list
    fillet: int
    kind: str = ""

    def quadric(self) -> np.ndarray:
        """M with ``(p - c)^T M (p - c) = 1`` on the surface, (3, 3)."""
        Q = np.asarray(self.rotation, float)
        return Q @ np.diag(1.0 / np.asarray(self.axes, float) ** 2) @ Q.T

    def half_extent(self) -> np.ndarray:
        """Half-extent of the bounding box along x, y, z (mm)."""
        Q = np.asarray(self.rotation, float)
        return np.sqrt(((Q * np.asarray(self.axes, float)[None, :]) ** 2).sum(axis=1))


@dataclass
class Fillet:
    """One fillet: a height-field grid and its pose on the belt.

    Attributes
    ----------
    grid : ndarray, shape (nv, nu)
        Height above the belt (mm) on a 0.5 mm grid in the fillet frame: rows
        along its length (v), columns across (u); ``grid[i, j]`` is at
        ``v = v0 + i * 0.5``, ``u = u0 + j * 0.5``.
    u0, v0 : float
        Grid origin (mm) in the fillet frame (centred on the fillet).
    center_xz : (float, float)
        Scene position (x, z) of the fillet frame origin.
    yaw : float
        Rotation (rad) of the fillet frame in the belt plane:
        ``(x, z) = center + [[cos, -sin], [sin, cos]] (u, v)``.
    length, width, thickness : float
        Nominal dimensions (mm); ``thickness`` is the grid maximum.
    contaminants : list of Contaminant
    """

    index: int
    grid: np.ndarray
    u0: float
    v0: float
    center_xz: tuple
    yaw: float
    length: float
    width: float
    thickness: float
    contaminants: list = field(default_factory=list)

    def params(self) -> np.ndarray:
        """Kernel parameter vector: xc, zc, cos, sin, u0, v0, spacing."""
        return np.array([self.center_xz[0], self.center_xz[1], math.cos(self.yaw), math.sin(self.yaw),
                         self.u0, self.v0, _GRID_MM])

    def bbox_xz(self) -> tuple[float, float, float, float]:
        """Scene bounding box (x_min, x_max, z_min, z_max) of the grid (mm)."""
        nv, nu = self.grid.shape
        u = self.u0 + np.array([0, nu - 1, 0, nu - 1]) * _GRID_MM
        v = self.v0 + np.array([0, 0, nv - 1, nv - 1]) * _GRID_MM
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        x = self.center_xz[0] + c * u - s * v
        z = self.center_xz[1] + s * u + c * v
        return float(x.min()), float(x.max()), float(z.min()), float(z.max())

    def height(self, x, z) -> np.ndarray:
        """Surface height above the belt (mm) at scene points (0 off the fillet)."""
        x = np.asarray(x, float)
        z = np.asarray(z, float)
        xb, zb = np.broadcast_arrays(x, z)
        out = _heights(self.grid, self.params(), np.ascontiguousarray(xb.ravel()), np.ascontiguousarray(zb.ravel()))
        return out.reshape(xb.shape)


def _smooth_field(rng: np.random.Generator, u: np.ndarray, v: np.ndarray, n: int = 5) -> np.ndarray:
    f = np.zeros(np.broadcast_shapes(u.shape, v.shape))
    for _ in range(n):
        lam = rng.uniform(25.0, 80.0)
        a = rng.uniform(0, 2 * np.pi)
        ph = rng.uniform(0, 2 * np.pi)
        f = f + np.cos(2 * np.pi * (np.cos(a) * u + np.sin(a) * v) / lam + ph)
    return f / np.sqrt(n / 2.0)


def make_fillet(rng: np.random.Generator, index: int = 0, *, length: float | None = None,
                width: float | None = None, thickness: float | None = None) -> Fillet:
    """A random chicken-breast-like fillet (centred at the origin, yaw 0).

    Parameters
    ----------
    rng : numpy.random.Generator
    index : int
        Fillet number.
    length, width, thickness : float, optional
        Nominal dimensions (mm); random in 120-200, 60-100, 20-35 by default.

    Returns
    -------
    Fillet
    """
    L = float(length if length is not None else rng.uniform(120.0, 200.0))
    W = float(width if width is not None else rng.uniform(60.0, 100.0))
    H = float(thickness if thickness is not None else rng.uniform(20.0, 35.0))
    for name, val, lo, hi in (("length", L, 40.0, 400.0), ("width", W, 20.0, 200.0), ("thickness", H, 2.0, 60.0)):
        if not lo <= val <= hi:
            raise ValueError(f"{name} must be within [{lo}, {hi}] mm, got {val}")
    pad = 2.0
    u = np.arange(-W / 2 - pad, W / 2 + pad + 1e-9, _GRID_MM)
    v = np.arange(-L / 2 - pad, L / 2 + pad + 1e-9, _GRID_MM)
    U, V = np.meshgrid(u, v)
    t = np.clip((V + L / 2) / L, 0.0, 1.0)
    pw = rng.uniform(0.7, 0.9)
    half_w = W / 2 * np.sin(np.pi * t ** pw) ** 0.65
    bend = rng.uniform(-0.12, 0.12) * W * np.sin(np.pi * t)
    peak = rng.uniform(0.3, 0.45)
    q = math.log(0.5) / math.log(peak)
    along = np.sin(np.pi * t ** q) ** 1.1
    with np.errstate(invalid="ignore", divide="ignore"):
        r2 = ((U - bend) / np.where(half_w > 1e-6, half_w, 1e-6)) ** 2
    cross = np.clip(1.0 - r2, 0.0, None) ** rng.uniform(0.75, 1.0)  # finite rim slope (45-60 deg)
    var = 1.0 + 0.05 * _smooth_field(rng, U, V)
    h = along * cross * var
    h = np.where((t > 0) & (t < 1), h, 0.0)
    h *= H / max(h.max(), 1e-9)
    if rng.random() < 0.5:  # mirror (left or right breast)
        h = h[:, ::-1]
    return Fillet(index=index, grid=np.ascontiguousarray(h, dtype=np.float64), u0=float(u[0]), v0=float(v[0]),
                  center_xz=(0.0, 0.0), yaw=0.0, length=L, width=W, thickness=float(h.max()))


def _random_contaminant(rng: np.random.Generator, fillet: Fillet, category: str, size: float) -> Contaminant | None:
    lo, hi = SIZE_RANGES_MM[category]
    kind = category
    fraction = 1.0
    material = {"bone": "bone", "metal": "steel", "glass": "glass", "stone": "stone", "plastic": "plastic"}[category]
    if category == "bone":
        if rng.random() < 0.5:
            kind, fraction = "bone_calcified", float(rng.uniform(0.75, 1.0))
        else:
            kind, fraction = "bone_partial", float(rng.uniform(0.4, 0.7))
        d = max(0.5, size * rng.uniform(0.2, 0.45))
        axes = [size / 2, d / 2, max(0.5, size * rng.uniform(0.2, 0.45)) / 2]
    elif category == "metal":
        axes = [size / 2, size * rng.uniform(0.5, 1.0) / 2, size * rng.uniform(0.5, 1.0) / 2]
    elif category == "glass":
        axes = [size / 2, size * rng.uniform(0.4, 0.8) / 2, min(size, rng.uniform(0.5, 1.5)) / 2]
    elif category == "stone":
        axes = [size / 2, size * rng.uniform(0.6, 1.0) / 2, size * rng.uniform(0.5, 0.9) / 2]
    else:
        axes = [size / 2, size * rng.uniform(0.4, 0.8) / 2, min(size, rng.uniform(0.5, 2.0)) / 2]
    Q = Rotation.random(random_state=rng.integers(2 ** 31)).as_matrix()
    c = Contaminant(category=category, material=material, fraction=fraction, size_mm=float(size),
                    center=[0.0, 0.0, 0.0], axes=[float(a) for a in axes], rotation=Q.tolist(), fillet=fillet.index,
                    kind=kind)
    ext = c.half_extent()
    # a position where the meat is thick enough (grid coordinates, fillet frame)
    need = 2 * ext[1] + 1.0
    ok = np.argwhere(fillet.grid >= max(need, 3.0))
    if len(ok) == 0:
        return None
    # keep away from the rim so the body lies inside the outline
    for _ in range(20):
        i, j = ok[rng.integers(len(ok))]
        u = fillet.u0 + j * _GRID_MM
        v = fillet.v0 + i * _GRID_MM
        hh = fillet.grid[i, j]
        y_top = hh - ext[1] - 0.3
        y_bot = ext[1] + 0.3
        height = rng.uniform(y_bot, y_top) if y_top > y_bot else hh / 2
        cc, ss = math.cos(fillet.yaw), math.sin(fillet.yaw)
        x = fillet.center_xz[0] + cc * u - ss * v
        z = fillet.center_xz[1] + ss * u + cc * v
        # every bbox corner at the body's height must be under the surface
        corners_h = fillet.height(x + np.array([-ext[0], ext[0], -ext[0], ext[0]]),
                                  z + np.array([-ext[2], -ext[2], ext[2], ext[2]]))
        if np.all(corners_h >= height + 0.3):
            c.center = [float(x), float(-height), float(z)]
            return c
    return None


def make_layout(rng: np.random.Generator, n_fillets: int, *, belt_x_range=(-145.0, 145.0), pitch_mm: float = 0.4,
                start_mm: float = 20.0, gap_mm=(15.0, 40.0), contaminated_fraction: float = 0.5,
                category_weights: dict | None = None, max_per_fillet: int = 4) -> "FilletLayout":
    """Fillets one after the other along the belt, half of them with contaminants.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_fillets : int
        Number of fillets (>= 0).
    belt_x_range : (float, float)
        Lateral extent (mm) where fillets may lie.
    pitch_mm : float
        Encoder pitch (mm per tick).
    start_mm : float
        Belt travel before the first fillet reaches the beam.
    gap_mm : (float, float)
        Range of the free gap between consecutive fillets (mm).
    contaminated_fraction : float
        Probability that a fillet carries contaminants (1 to ``max_per_fillet``).
    category_weights : dict, optional
        Relative frequency of each category (default bone 0.5, others 0.125).

    Returns
    -------
    FilletLayout
    """
    if int(n_fillets) < 0:
        raise ValueError(f"n_fillets must be >= 0, got {n_fillets}")
    weights = category_weights or {"bone": 0.5, "metal": 0.125, "glass": 0.125, "stone": 0.125, "plastic": 0.125}
    bad = set(weights) - set(CATEGORIES)
    if bad:
        raise ValueError(f"category_weights has unknown categories {sorted(bad)}; expected {CATEGORIES}")
    cats = list(weights)
    p = np.array([weights[c] for c in cats], float)
    p /= p.sum()
    fillets = []
    z_cursor = -start_mm  # scene z of the next fillet's leading edge (the beam meets larger z first)
    x_lo, x_hi = belt_x_range
    for i in range(int(n_fillets)):
        f = make_fillet(rng, i)
        f.yaw = float(rng.uniform(0, 2 * np.pi))
        # lateral placement inside the belt region
        f.center_xz = (0.0, 0.0)
        bx0, bx1, bz0, bz1 = f.bbox_xz()
        room = (x_hi - x_lo) - (bx1 - bx0) - 4.0
        xoff = x_lo + 2.0 - bx0 + (rng.uniform(0, room) if room > 0 else room / 2)
        # leading edge (max z) at z_cursor
        f.center_xz = (float(xoff), float(z_cursor - bz1))
        _, _, bz0, bz1 = f.bbox_xz()
        z_cursor = bz0 - rng.uniform(*gap_mm)
        if rng.random() < contaminated_fraction:
            for _ in range(int(rng.integers(1, max_per_fillet + 1))):
                cat = cats[int(rng.choice(len(cats), p=p))]
                lo, hi = SIZE_RANGES_MM[cat]
                c = _random_contaminant(rng, f, cat, float(rng.uniform(lo, hi)))
                if c is not None:
                    f.contaminants.append(c)
        fillets.append(f)
    n_ticks = int(math.ceil((-z_cursor + start_mm) / pitch_mm))
    return FilletLayout(fillets=fillets, pitch_mm=pitch_mm, n_ticks=n_ticks)


@dataclass
class FilletLayout:
    """Fillets on the belt and the number of ticks of their pass.

    A scene point (x, y, z) lies in the beam plane at tick ``k = -z / pitch``.
    """

    fillets: list
    pitch_mm: float
    n_ticks: int

    # --- the twin's Scene protocol (foodvision.sim.scene) -----------------------------
    def surface_height(self, x, z) -> np.ndarray:
        """Height (mm) of the top surface above the belt at scene (x, z); 0 on the bare belt."""
        x = np.asarray(x, float)
        z = np.asarray(z, float)
        xb, zb = np.broadcast_arrays(x, z)
        out = np.zeros(xb.shape)
        for f in self.fillets:
            x0, x1, z0, z1 = f.bbox_xz()
            m = (xb >= x0) & (xb <= x1) & (zb >= z0) & (zb <= z1)
            if m.any():
                out[m] = np.maximum(out[m], f.height(xb[m], zb[m]))
        return out

    def xray_path_lengths(self, z, source_xy, directions) -> dict[str, np.ndarray]:
        """Length (mm) of each fan-beam ray inside each material, per scene slice.

        Parameters
        ----------
        z : array_like, shape (M,)
            Scene slices (the beam plane at a tick, plus sub-slices).
        source_xy : array_like, shape (2,)
            Focal spot (X_w, Y_w).
        directions : array_like, shape (N, 2)
            Unit ray directions.

        Returns
        -------
        dict
            ``{material: (M, N)}``: ``meat`` and every contaminant material
            present (a contaminant replaces meat; partly calcified bone counts
            its calcified fraction as ``bone`` and the rest as meat).  Pass
            :func:`foodvision.sim.materials.transmission` as the twin's
            transmission model to get the beam-hardened line.
        """
        zs = np.ascontiguousarray(np.asarray(z, float).ravel())
        src = np.asarray(source_xy, float)
        dirs = np.ascontiguousarray(np.asarray(directions, float))
        M, N = zs.size, dirs.shape[0]
        meat = np.zeros((M, N))
        other: dict[str, np.ndarray] = {}
        for f in self.fillets:
            if not _accumulate_meat_paths(meat, f, zs, src, dirs):
                continue
            for c in f.contaminants:
                ext = c.half_extent()
                csel = np.abs(zs - c.center[2]) <= ext[2]
                if not csel.any():
                    continue
                ch = np.zeros((M, N))
                ch[csel] = _chords(c.quadric(), np.asarray(c.center, float), np.ascontiguousarray(zs[csel]),
                                   src[0], src[1], dirs)
                meat -= c.fraction * ch
                other[c.material] = other.get(c.material, 0.0) + c.fraction * ch
        out = {"meat": np.clip(meat, 0.0, None)} if (meat > 0).any() else {}
        out.update(other)
        return out

    def tick_range(self, f: Fillet, margin: int = 2) -> tuple[int, int]:
        """Ticks [k0, k1) during which fillet ``f`` (bbox) crosses the beam plane."""
        _, _, z0, z1 = f.bbox_xz()
        k0 = max(0, int(math.floor(-z1 / self.pitch_mm)) - margin)
        k1 = min(self.n_ticks, int(math.ceil(-z0 / self.pitch_mm)) + margin + 1)
        return k0, k1

    def truth(self, xray=None) -> dict[str, Any]:
        """JSON-able truth: fillets (tick range, pose, size) and contaminants.

        With ``xray`` (an object with ``project((N, 2)) -> u``), each
        contaminant also gets its tick and its detector coordinate ``u``.
        """
        out = {"format": "foodvision-fillet-truth", "format_version": FILLET_FORMAT_VERSION,
               "pitch_mm": self.pitch_mm, "n_ticks": self.n_ticks, "fillets": []}
        for f in self.fillets:
            k0, k1 = self.tick_range(f, margin=0)
            cs = []
            for c in f.contaminants:
                d = asdict(c)
                d["tick"] = -c.center[2] / self.pitch_mm
                if xray is not None:
                    d["u"] = float(xray.project(np.array([[c.center[0], c.center[1]]]))[0])
                cs.append(d)
            out["fillets"].append({"index": f.index, "ticks": [k0, k1], "center_xz": list(f.center_xz),
                                   "yaw": f.yaw, "length": f.length, "width": f.width,
                                   "thickness": f.thickness, "contaminants": cs})
        return out


# ============================================================================ kernels
@numba.njit(cache=True, nogil=True)
def _h1(grid, p, x, z):
    du = x - p[0]
    dz = z - p[1]
    u = p[2] * du + p[3] * dz
    v = -p[3] * du + p[2] * dz
    fj = (u - p[4]) / p[6]
    fi = (v - p[5]) / p[6]
    nv, nu = grid.shape
    if fi < 0.0 or fj < 0.0 or fi > nv - 1.0 or fj > nu - 1.0:
        return 0.0
    i = int(fi)
    j = int(fj)
    if i >= nv - 1:
        i = nv - 2
    if j >= nu - 1:
        j = nu - 2
    a = fi - i
    b = fj - j
    return ((1 - a) * ((1 - b) * grid[i, j] + b * grid[i, j + 1])
            + a * ((1 - b) * grid[i + 1, j] + b * grid[i + 1, j + 1]))


@numba.njit(cache=True, nogil=True)
def _heights(grid, p, xs, zs):
    out = np.empty(xs.shape[0])
    for n in range(xs.shape[0]):
        out[n] = _h1(grid, p, xs[n], zs[n])
    return out


@numba.njit(cache=True, nogil=True)
def _meat_paths(grid, p, zs, hmax_t, xlo_t, xhi_t, sx, sy, dirs):
    """Meat path length (mm) along each ray (source + lam dir) in each slice z.

    The ray is marched upward from the belt to the
    slice's maximum height ``hmax_t`` in 1 mm height steps; a crossing of the surface is located by
    linear interpolation of ``h(X) - height`` (exact for a locally planar
    surface); re-entries are counted.  Rays whose footprint misses the slice's
    extent ``[xlo_t, xhi_t]`` are skipped.
    """
    nt = zs.shape[0]
    npx = dirs.shape[0]
    out = np.zeros((nt, npx))
    dy_step = 1.0
    for t in range(nt):
        hm = hmax_t[t]
        if hm <= 0.0:
            continue
        nstep = int(hm / dy_step) + 2
        z = zs[t]
        for j in range(npx):
            dx = dirs[j, 0]
            dyy = dirs[j, 1]
            lam0 = (0.0 - sy) / dyy
            lam1 = (-hm - sy) / dyy
            x0 = sx + lam0 * dx
            x1 = sx + lam1 * dx
            if max(x0, x1) < xlo_t[t] or min(x0, x1) > xhi_t[t]:
                continue
            dl = dy_step / dyy
            acc = 0.0
            g_prev = _h1(grid, p, x0, z)
            for k in range(1, nstep):
                lam = (-k * dy_step - sy) / dyy
                g = _h1(grid, p, sx + lam * dx, z) - k * dy_step
                if g_prev > 0.0 and g > 0.0:
                    acc += dl
                elif g_prev > 0.0 and g <= 0.0:
                    acc += dl * g_prev / (g_prev - g)
                elif g_prev <= 0.0 and g > 0.0:
                    acc += dl * g / (g - g_prev)
                g_prev = g
            out[t, j] = acc
    return out


def _accumulate_meat_paths(meat: np.ndarray, f: "Fillet", zs: np.ndarray, src: np.ndarray,
                           dirs: np.ndarray) -> bool:
    """``meat[t] = max(meat[t], path through fillet f)`` for the slices ``zs`` (mm) that ``f`` spans.

    ``meat`` is ``(len(zs), len(dirs))`` mm, updated in place; returns False (and
    leaves it alone) when ``f`` spans none of the slices.
    """
    _, _, z0, z1 = f.bbox_xz()
    sel = (zs >= z0 - 1) & (zs <= z1 + 1)
    if not sel.any():
        return False
    zz = np.ascontiguousarray(zs[sel])
    meat[sel] = np.maximum(meat[sel], _meat_paths(f.grid, f.params(), zz, *_slice_extents(f, zz),
                                                  src[0], src[1], dirs))
    return True


def _slice_extents(f: "Fillet", zs: np.ndarray, margin: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per slice z: max height and x-extent of the fillet (mm)."""
    x0, x1, _, _ = f.bbox_xz()
    xs = np.arange(x0, x1 + 1e-9, 0.5)
    h = f.height(xs[None, :] + 0 * zs[:, None], zs[:, None] + 0 * xs[None, :])
    hmax = h.max(axis=1)
    pos = h > 0
    any_ = pos.any(axis=1)
    first = np.argmax(pos, axis=1)
    last = xs.size - 1 - np.argmax(pos[:, ::-1], axis=1)
    xlo = np.where(any_, xs[first] - margin, np.inf)
    xhi = np.where(any_, xs[last] + margin, -np.inf)
    return np.where(any_, hmax + 0.5, 0.0), xlo, xhi


@numba.njit(cache=True, nogil=True)
def _chords(M, c, zs, sx, sy, dirs):
    """Chord length (mm) of each ray (in slice z) through the ellipsoid (M, c)."""
    nt = zs.shape[0]
    npx = dirs.shape[0]
    out = np.zeros((nt, npx))
    for t in range(nt):
        q0 = sx - c[0]
        q1 = sy - c[1]
        q2 = zs[t] - c[2]
        Cq = (q0 * (M[0, 0] * q0 + M[0, 1] * q1 + M[0, 2] * q2) + q1 * (M[1, 0] * q0 + M[1, 1] * q1 + M[1, 2] * q2)
              + q2 * (M[2, 0] * q0 + M[2, 1] * q1 + M[2, 2] * q2)) - 1.0
        for j in range(npx):
            d0 = dirs[j, 0]
            d1 = dirs[j, 1]
            A = d0 * (M[0, 0] * d0 + M[0, 1] * d1) + d1 * (M[1, 0] * d0 + M[1, 1] * d1)
            B = d0 * (M[0, 0] * q0 + M[0, 1] * q1 + M[0, 2] * q2) + d1 * (M[1, 0] * q0 + M[1, 1] * q1 + M[1, 2] * q2)
            disc = B * B - A * Cq
            if disc > 0.0:
                out[t, j] = 2.0 * math.sqrt(disc) / A
    return out


@numba.njit(cache=True, nogil=True)
def _rows_at_columns(cols, rows, vis, ncol, out):
    """Per tick, stripe row at each integer column by linear interpolation along visible samples.

    ``out`` (nt, ncol) is filled where a visible segment covers the column;
    where two segments cover a column the lower (larger-row) one wins.  Columns
    spanned by the samples but not covered are set NaN (occluded), others are left.
    """
    nt, ns = cols.shape
    for t in range(nt):
        cmin = 1e18
        cmax = -1e18
        for i in range(ns):
            c = cols[t, i]
            if c == c:
                cmin = min(cmin, c)
                cmax = max(cmax, c)
        if cmax < cmin:
            continue
        a = max(0, int(math.ceil(cmin)))
        b = min(ncol - 1, int(math.floor(cmax)))
        for cc in range(a, b + 1):
            out[t, cc] = np.nan
        for i in range(ns - 1):
            if not (vis[t, i] and vis[t, i + 1]):
                continue
            c0 = cols[t, i]
            c1 = cols[t, i + 1]
            r0 = rows[t, i]
            r1 = rows[t, i + 1]
            if not (c0 == c0 and c1 == c1 and r0 == r0 and r1 == r1):
                continue
            if abs(c1 - c0) > 6.0:
                continue
            lo = min(c0, c1)
            hi = max(c0, c1)
            ka = max(0, int(math.ceil(lo)))
            kb = min(ncol - 1, int(math.floor(hi)))
            for cc in range(ka, kb + 1):
                w = (cc - c0) / (c1 - c0) if c1 != c0 else 0.0
                r = r0 + w * (r1 - r0)
                cur = out[t, cc]
                if cur != cur or r > cur:
                    out[t, cc] = r
    return out


_NORMAL_TABLE = np.random.default_rng(20240601).standard_normal(1 << 12)  # small: stays in L1 cache
_NORMAL_TABLE_2 = np.random.default_rng(20240602).standard_normal(1 << 12)


@numba.njit(cache=True, inline="always")
def _xorshift(state):
    x = state[0]
    x ^= (x << np.uint64(13)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    x ^= x >> np.uint64(7)
    x ^= (x << np.uint64(17)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    state[0] = x
    return x


@numba.njit(cache=True, nogil=True)
def _render_columns(rows_true, amp, sigma, looks, noise, bg, half, nrow, want_windows, thresh_frac, seed, table,
                    table2, prof_row, prof_amp, win, win_row0):
    """Render each column's stripe window and (smart camera) its centre-of-gravity row.

    rows_true, amp, sigma: (nt, ncol). Outputs prof_row (float32, NaN none), prof_amp (uint8),
    and if want_windows: win (nt, ncol, 2*half+1) uint8 and win_row0 (nt, ncol) int32.
    Speckle: ``table2`` holds log-normal intensity factors with the mean (1)
    and variance (1/looks) of fully developed speckle averaged over ``looks``
    looks; ``table`` standard normal deviates (read noise).
    """
    nt, ncol = rows_true.shape
    W = 2 * half + 1
    vals = np.empty(W)
    state = np.empty(1, dtype=np.uint64)
    for t in range(nt):
        state[0] = (np.uint64(seed) * np.uint64(2654435761) + np.uint64(t) * np.uint64(40503)
                    + np.uint64(88172645463325252))
        for _ in range(4):
            _xorshift(state)
        for c in range(ncol):
            r = rows_true[t, c]
            if r != r or amp[t, c] <= 0.0:
                prof_row[t, c] = np.nan
                prof_amp[t, c] = 0
                if want_windows:
                    win_row0[t, c] = -1
                continue
            r0 = int(math.floor(r + 0.5)) - half
            s2 = 2.0 * sigma[t, c] * sigma[t, c]
            vmax = 0.0
            # Gaussian profile by recurrence: g(k+1) = g(k) q(k), q(k+1) = q(k) exp(-2 / s2)
            e0 = r0 - r
            g = math.exp(-e0 * e0 / s2)
            q = math.exp(-(2.0 * e0 + 1.0) / s2)
            qq = math.exp(-2.0 / s2)
            for k in range(W):
                rr = r0 + k
                d2 = (rr - r) ** 2
                gk = g
                g *= q
                q *= qq
                if rr < 0 or rr >= nrow:
                    vals[k] = 0.0
                    continue
                if d2 >= 4.5 * s2 and not want_windows:
                    # outside the stripe's support the pixel is background: far below the
                    # centre-of-gravity threshold, so it does not enter the estimate
                    vals[k] = bg
                    continue
                x = _xorshift(state)
                v = bg + noise * table[int(x & np.uint64(0xFFF))]
                if d2 < 4.5 * s2:
                    v += amp[t, c] * gk * table2[int((x >> np.uint64(20)) & np.uint64(0xFFF))]
                v = min(255.0, max(0.0, math.floor(v + 0.5)))
                vals[k] = v
                if v > vmax:
                    vmax = v
            if want_windows:
                win_row0[t, c] = r0
                for k in range(W):
                    win[t, c, k] = np.uint8(vals[k])
            # on-sensor estimator: centre of gravity above a threshold
            th = bg + thresh_frac * (vmax - bg)
            sw = 0.0
            swr = 0.0
            for k in range(W):
                e = vals[k] - th
                if e > 0.0:
                    sw += e
                    swr += e * (r0 + k)
            if sw > 0.0 and vmax - bg > 4.0 * noise + 4.0:
                prof_row[t, c] = swr / sw
                prof_amp[t, c] = np.uint8(vmax)
            else:
                prof_row[t, c] = np.nan
                prof_amp[t, c] = 0


# ============================================================================ imaging
def _xray_geometry(xray_spec) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    src = np.asarray(xray_spec.source_xy(), float)
    return src, xray_spec.ray_directions


def true_path_lengths(layout: FilletLayout, xray_spec, ticks) -> np.ndarray:
    """True meat path length (mm) of every detector pixel's central ray at the given ticks.

    Parameters
    ----------
    layout : FilletLayout
    xray_spec : XraySpec
        The rig's X-ray description (true geometry).
    ticks : array_like of int, shape (T,)

    Returns
    -------
    ndarray, shape (T, n_pixels)
        The path from the surface to the belt (the quantity the range line
        estimates through LUT_PATH); contaminants are not subtracted.
    """
    ticks = np.asarray(ticks, dtype=np.int64)
    src, raydir = _xray_geometry(xray_spec)
    dirs = np.ascontiguousarray(raydir(np.arange(xray_spec.n_pixels, dtype=float)))
    out = np.zeros((len(ticks), xray_spec.n_pixels))
    zs = -ticks * layout.pitch_mm
    for f in layout.fillets:
        x0, x1, z0, z1 = f.bbox_xz()
        sel = (zs >= z0) & (zs <= z1)
        if sel.any():
            zz = np.ascontiguousarray(zs[sel])
            out[sel] = np.maximum(out[sel], _meat_paths(f.grid, f.params(), zz, *_slice_extents(f, zz),
                                                        src[0], src[1], dirs))
    return out


def render_xray_lines(layout: FilletLayout, xray_spec, k0: int, k1: int, rng: np.random.Generator,
                      spectrum: Spectrum | None = None, gain_adu_px=None, dark_px=None) -> dict[str, np.ndarray]:
    """Render X-ray lines for ticks [k0, k1).

    Parameters
    ----------
    layout : FilletLayout
    xray_spec : XraySpec
        True geometry and image formation of the rig's X-ray line.
    k0, k1 : int
        Tick range.
    rng : numpy.random.Generator
    spectrum : Spectrum, optional
        Tube spectrum (beam hardening); default ``Spectrum()``.
    gain_adu_px, dark_px : ndarray, shape (n_pixels,), optional
        Fixed-pattern per-pixel gain (ADU per photon) and dark level (ADU), as
        the twin's :class:`~foodvision.sim.xray_render.XrayDetector` holds
        them (default: the spec's nominal values).

    Returns
    -------
    dict
        ``adu`` uint16 (k1 - k0, n_pixels), ``transmission`` float (noise-free
        I/I0 before blur), ``meat_path`` (mm, central rays).
    """
    spectrum = spectrum or Spectrum()
    n = xray_spec.n_pixels
    nt = k1 - k0
    ss = max(1, int(xray_spec.supersample))
    src, raydir = _xray_geometry(xray_spec)
    u = np.arange(n, dtype=float)
    dirs = np.ascontiguousarray(raydir(u))
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    dirs_sub = [np.ascontiguousarray(raydir(u + o)) for o in sub]
    ticks = np.arange(k0, k1)
    zs = -ticks * layout.pitch_mm
    meat = np.zeros((nt, n))
    E = spectrum.energies
    w = spectrum.weights
    mu_meat = mu_linear("meat", E)
    # per-material extra attenuation: sum over sub-rays of exp
    extra = []  # list of (chord_total (nt, ss*ss, n), mu (nE,)) replacing meat
    for f in layout.fillets:
        if not _accumulate_meat_paths(meat, f, zs, src, dirs):
            continue
        for c in f.contaminants:
            ext = c.half_extent()
            csel = np.abs(zs - c.center[2]) <= ext[2] + layout.pitch_mm
            if not csel.any():
                continue
            M = c.quadric()
            cen = np.asarray(c.center, float)
            ch = np.zeros((nt, ss * ss, n))
            zsel = zs[csel]
            for a, oz in enumerate(sub * float(xray_spec.slice_mm)):
                for b, dsub in enumerate(dirs_sub):
                    ch[csel, a * ss + b] = _chords(M, cen, np.ascontiguousarray(zsel + oz), src[0], src[1], dsub)
            mu_c = c.fraction * mu_linear(c.material, E) + (1 - c.fraction) * mu_meat
            extra.append((ch, mu_c))
    # polychromatic transmission, averaged over sub-rays where contaminants are
    T = np.ones((nt, n))
    mi, mj = np.nonzero(meat > 0)
    if len(mi):
        mm = meat[mi, mj]
        tm = np.zeros(mm.shape)
        for k in range(len(E)):
            tm += w[k] * np.exp(-mu_meat[k] * mm)
        T[mi, mj] = tm
    if extra:
        hit = np.zeros((nt, n), bool)
        for ch, _ in extra:
            hit |= ch.max(axis=1) > 0
        ii, jj = np.nonzero(hit)
        if len(ii):
            m = meat[ii, jj][:, None]  # (H, 1)
            att = np.zeros((len(E), len(ii), ss * ss))
            tot = np.zeros((len(ii), ss * ss))
            for ch, mu_c in extra:
                cc = ch[ii, :, jj]
                tot += cc
                att += mu_c[:, None, None] * cc[None]
            lm = np.maximum(m - tot, 0.0)
            att += mu_meat[:, None, None] * lm[None]
            T[ii, jj] = np.einsum("k,khs->h", w, np.exp(-att)) / (ss * ss)
    gain = np.full(n, float(xray_spec.gain_adu)) if gain_adu_px is None else np.asarray(gain_adu_px, float)
    dark_px = np.full(n, float(xray_spec.dark_adu)) if dark_px is None else np.asarray(dark_px, float)
    # as the twin's detector: scintillator blur of the expected signal, then photon noise
    Tb = gaussian_filter1d(T, float(xray_spec.blur_sigma_px), axis=1, mode="nearest") \
        if xray_spec.blur_sigma_px > 0 else T
    photons = rng.poisson(float(xray_spec.i0_photons) * Tb).astype(np.float64)
    adu = dark_px[None, :] + gain[None, :] * photons + rng.normal(0, 2.0, (nt, n))
    adu = np.clip(np.rint(adu), 0, 65535).astype(np.uint16)
    return {"adu": adu, "transmission": T, "meat_path": meat}


@dataclass
class StripeOptics:
    """How the laser stripe looks in a CCD column.

    ``albedo_meat`` / ``albedo_belt`` scale the rig's ``laser_peak`` grey level;
    ``sigma_meat_px`` / ``sigma_belt_px`` are the profile widths (meat scatters
    the light below its surface, so its stripe is wider); ``speckle_looks`` is
    the number of speckle looks per pixel (speckle contrast 1/sqrt(looks)); ``half``
    the half-height of a column window; ``threshold`` the on-sensor
    centre-of-gravity threshold as a fraction of the peak above background;
    ``background`` the dark grey level behind the laser filter.
    """

    albedo_meat: float = 0.75
    albedo_belt: float = 0.35
    sigma_meat_px: float = 1.8
    sigma_belt_px: float = 1.1
    speckle_looks: float = 25.0
    half: int = 5
    threshold: float = 0.4
    background: float = 6.0
    sample_mm: float = 1.0


def _sheet_z(laser, x, y) -> np.ndarray:
    """World Z_w (mm) of the laser sheet over (X_w, Y_w); exactly 0 for a sheet in the beam plane."""
    x = np.asarray(x, float)
    if laser is None or _aligned(laser):
        return np.zeros(np.broadcast_shapes(x.shape, np.shape(y)))
    return np.asarray(laser.z_at(x, y), float) + np.zeros(np.broadcast_shapes(x.shape, np.shape(y)))


def _aligned(laser) -> bool:
    return laser is None or (laser.offset_mm == 0.0 and laser.tilt_x == 0.0 and laser.tilt_y == 0.0)


class _CameraStripe:
    """Per-camera cache: the belt-only stripe and the camera geometry (``laser``: the rig's sheet)."""

    def __init__(self, spec, belt_x_range, sample_mm: float, laser=None) -> None:
        self.spec = spec
        self.cam = spec.camera()
        self.center = self.cam.center_world
        self.laser = laser
        x = np.arange(belt_x_range[0] - 30.0, belt_x_range[1] + 30.0 + 1e-9, sample_mm)
        P = np.column_stack([x, np.zeros_like(x), _sheet_z(laser, x, 0.0)])
        px = self.cam.project(P)
        out = np.full((1, spec.width), np.nan)
        cols = px[:, 0][None]
        rows = px[:, 1][None]
        ok = (np.isfinite(cols) & (rows >= 0) & (rows <= spec.height - 1))
        _rows_at_columns(np.where(ok, cols, np.nan), rows, ok, spec.width, out)
        self.belt_rows = out[0]
        self.x_samples = x
        seen = x[ok[0]]
        self.x_lo = float(seen.min()) - 5.0 if seen.size else np.inf
        self.x_hi = float(seen.max()) + 5.0 if seen.size else -np.inf


def render_stripe_rows(layout: FilletLayout, rig, k0: int, k1: int, optics: StripeOptics | None = None,
                       cams: dict | None = None) -> dict[str, dict[str, np.ndarray]]:
    """True stripe row (sub-pixel) per CCD column for ticks [k0, k1), with occlusion.

    The stripe is where the rig's laser sheet (``rig.laser``: ``Z_w = offset_mm
    + tan(tilt_y) X_w + tan(tilt_x) Y_w``) meets the surface, as in the twin's
    full-frame renderer (:func:`foodvision.sim.ccd_render.stripe_points`): at
    tick k the point at X_w has height h with ``h = h_scene(X_w, Z_w(X_w, -h)
    - k pitch)`` (three fixed-point steps from the beam plane), is projected
    from world (X_w, -h, Z_w) and is visible when its line of sight clears the
    surface.  A sheet in the beam plane (the default) gives Z_w = 0.

    Returns ``{camera: {"row": (nt, width) float (NaN: no stripe seen),
    "on_meat": (nt, width) bool}}``.
    """
    optics = optics or StripeOptics()
    laser = getattr(rig, "laser", None)
    aligned = _aligned(laser)
    cams = cams or {n: _CameraStripe(s, rig.belt_x_range, optics.sample_mm, laser) for n, s in rig.ccds.items()}
    nt = k1 - k0
    ticks = np.arange(k0, k1)
    zs = -ticks * layout.pitch_mm
    out = {name: {"row": np.repeat(cs.belt_rows[None], nt, axis=0), "on_meat": np.zeros((nt, cs.spec.width), bool)}
           for name, cs in cams.items()}
    reach = 50.0  # mm: horizontal reach of a sight line below the fillet's top (cameras ~41 deg off vertical)
    if aligned:
        z_lo = z_hi = 0.0
    else:  # extent of the sheet along Z_w over the belt region (X_w in the belt, heights 0-60 mm)
        cx = np.array(rig.belt_x_range, float)[[0, 1, 0, 1]]
        cy = np.array([0.0, 0.0, -60.0, -60.0])
        zc = _sheet_z(laser, cx, cy)
        z_lo, z_hi = float(zc.min()), float(zc.max())
    for f in layout.fillets:
        x0, x1, z0, z1 = f.bbox_xz()
        # slices whose sheet cut (scene z = zs + Z_w) can meet the fillet
        sel = np.nonzero((zs >= z0 - 1 - z_hi) & (zs <= z1 + 1 - z_lo))[0]
        if len(sel) == 0:
            continue
        # extent of the fillet within +-reach along z of each slice, plus a lateral margin
        zz = zs[sel]
        _, xlo, xhi = _slice_extents(f, zz if aligned else zz + 0.5 * (z_lo + z_hi), margin=0.0)
        w = int(math.ceil((reach + 0.5 * (z_hi - z_lo)) / layout.pitch_mm))
        fin = np.isfinite(xlo)
        xlo_w = minimum_filter1d(np.where(fin, xlo, 1e9), 2 * w + 1, mode="constant", cval=1e9) - 15.0
        xhi_w = maximum_filter1d(np.where(fin, xhi, -1e9), 2 * w + 1, mode="constant", cval=-1e9) + 15.0
        # slices beyond the bbox: the window is empty
        xs = np.arange(x0 - 20.0, x1 + 20.0 + 1e-9, optics.sample_mm)
        X = np.broadcast_to(xs[None], (len(sel), xs.size))
        Z = np.broadcast_to(zz[:, None], X.shape)
        active = (X >= xlo_w[:, None]) & (X <= xhi_w[:, None])
        h = np.zeros(X.shape)
        Zw = np.zeros(X.shape)  # world Z_w of the stripe point (the sheet); 0 in the beam plane
        if aligned:
            h[active] = f.height(X[active], Z[active])
        else:
            xa, za = X[active], Z[active]
            ha = np.zeros(xa.shape)
            for _ in range(3):  # fixed point: the sheet's Z_w depends on the height where it lands
                ha = f.height(xa, za + _sheet_z(laser, xa, -ha))
            h[active] = ha
            Zw[active] = _sheet_z(laser, xa, -ha)
        for name, cs in cams.items():
            spec = cs.spec
            m = active & (X >= cs.x_lo) & (X <= cs.x_hi)
            if not m.any():
                continue
            idx = np.nonzero(m)
            vis = np.zeros(X.shape, bool)
            vis[idx] = _visible_world(f, cs.center, X[idx], h[idx], Z[idx], None if aligned else Zw[idx])
            pc = np.full(X.shape, np.nan)
            pr = np.full(X.shape, np.nan)
            px = cs.cam.project(np.column_stack([X[idx], -h[idx], Zw[idx]]))
            pc[idx] = px[:, 0]
            pr[idx] = px[:, 1]
            inside = np.isfinite(pc) & (pr >= 0) & (pr <= spec.height - 1)
            vis &= inside
            pc = np.ascontiguousarray(np.where(inside, pc, np.nan))
            blk = out[name]["row"][sel]
            _rows_at_columns(pc, np.ascontiguousarray(pr), np.ascontiguousarray(vis), spec.width, blk)
            out[name]["row"][sel] = blk
            hm = np.zeros_like(blk)
            _rows_at_columns(pc, np.ascontiguousarray(np.where(h > 0.2, 1.0, 0.0)), np.ascontiguousarray(vis),
                             spec.width, hm)
            out[name]["on_meat"][sel] |= hm > 0.5
    return out


def _visible_world(f: Fillet, cw: np.ndarray, X: np.ndarray, h: np.ndarray, Z: np.ndarray,
                   Zw: np.ndarray | None = None) -> np.ndarray:
    """Visibility of surface points (scene x, height h) from a camera at world ``cw``.

    ``Z`` is the scene z of the beam plane at the point's tick and ``Zw`` the
    point's world Z_w on the laser sheet (None: 0, the sheet in the beam
    plane): the point is at scene z ``Z + Zw`` and the camera, fixed in the
    world, at scene z ``Z + cw[2]``.
    """
    px = np.ascontiguousarray(X.ravel())
    py = np.ascontiguousarray(-h.ravel())
    if Zw is None:
        pz = np.ascontiguousarray(Z.ravel())
        cz = np.full(px.shape[0], float(cw[2]))
    else:
        zw = np.asarray(Zw, float).ravel()
        pz = np.ascontiguousarray(Z.ravel() + zw)
        cz = np.ascontiguousarray(float(cw[2]) - zw)
    vis = np.empty(px.shape[0], bool)
    # segment P -> C in the scene frame: C = P + (cw0 - px, cw1 - py, cz)
    _visible_rel(f.grid, f.params(), f.thickness + 0.5, px, py, pz, cw[0], cw[1], cz, 1.5, vis)
    return vis.reshape(X.shape)


@numba.njit(cache=True, nogil=True)
def _visible_rel(grid, p, hmax, px, py, pz, cx, cy, cz, step, out):
    n = px.shape[0]
    for i in range(n):
        out[i] = True
        hx = cx - px[i]
        hy = cy - py[i]
        hz = cz[i]  # camera z relative to the point, along the belt
        if hy >= 0.0:
            continue
        horiz = math.sqrt(hx * hx + hz * hz)
        h0 = -py[i]
        tmax = (hmax - h0) / (-hy)
        if tmax <= 0.0:
            continue
        dt = step / max(horiz, 1e-9)
        t = dt
        while t < tmax:
            x = px[i] + t * hx
            z = pz[i] + t * hz
            hr = h0 + t * (-hy)
            if _h1(grid, p, x, z) > hr + 0.05:
                out[i] = False
                break
            t += dt


def _column_optics(rig, name: str, on_meat: np.ndarray, optics: StripeOptics) -> tuple[np.ndarray, np.ndarray]:
    peak = float(rig.ccds[name].laser_peak)
    amp = np.where(on_meat, optics.albedo_meat * peak, optics.albedo_belt * peak) - optics.background
    sig = np.where(on_meat, optics.sigma_meat_px, optics.sigma_belt_px)
    return amp, sig


def render_stripe_windows(layout: FilletLayout, rig, k0: int, k1: int, seed: int = 0,
                          optics: StripeOptics | None = None, cams: dict | None = None,
                          want_windows: bool = True) -> dict[str, dict[str, np.ndarray]]:
    """Rendered stripe windows per CCD column (what a camera's region of interest holds).

    Returns ``{camera: {"window": (nt, width, 2 half + 1) uint8, "row0": (nt,
    width) int32 (first row of the window, -1: nothing), "row_true": (nt,
    width), "profile_row": (nt, width) float32 on-sensor centre of gravity,
    "profile_amp": (nt, width) uint8}}``.
    """
    optics = optics or StripeOptics()
    truth = render_stripe_rows(layout, rig, k0, k1, optics, cams)
    ls = math.sqrt(math.log(1.0 + 1.0 / float(optics.speckle_looks)))
    speckle = np.exp(ls * _NORMAL_TABLE_2 - 0.5 * ls * ls)
    out = {}
    for name, tr in truth.items():
        spec = rig.ccds[name]
        amp, sig = _column_optics(rig, name, tr["on_meat"], optics)
        nt, ncol = tr["row"].shape
        W = 2 * optics.half + 1
        pr = np.empty((nt, ncol), np.float32)
        pa = np.empty((nt, ncol), np.uint8)
        win = np.zeros((nt, ncol, W) if want_windows else (1, 1, W), np.uint8)
        r0 = np.zeros((nt, ncol) if want_windows else (1, 1), np.int32)
        _render_columns(np.ascontiguousarray(tr["row"]), np.ascontiguousarray(amp), np.ascontiguousarray(sig),
                        float(optics.speckle_looks), float(spec.noise_sigma), float(optics.background),
                        int(optics.half), int(spec.height), bool(want_windows), float(optics.threshold),
                        (int(seed) * 4 + list(truth).index(name)) % (2 ** 62) + 1, _NORMAL_TABLE, speckle,
                        pr, pa, win, r0)
        d = {"row_true": tr["row"], "profile_row": pr, "profile_amp": pa, "on_meat": tr["on_meat"]}
        if want_windows:
            d["window"] = win
            d["row0"] = r0
        out[name] = d
    return out


# ============================================================================ the pass
def _fixed_pattern(xray_spec, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = xray_spec.n_pixels
    gain = float(xray_spec.gain_adu) * (1.0 + float(xray_spec.gain_spread) * rng.standard_normal(n))
    dark = float(xray_spec.dark_adu) + float(xray_spec.dark_spread) * rng.standard_normal(n)
    return gain, dark


def _references(xray_spec, gain, dark, rng) -> tuple[np.ndarray, np.ndarray]:
    n = xray_spec.n_pixels
    m = max(1, int(xray_spec.n_reference_lines))
    dark_lines = dark[None] + rng.normal(0, 2.0, (m, n))
    ph = rng.poisson(float(xray_spec.i0_photons), (m, n)).astype(float)
    bright = dark[None] + gain[None] * ph + rng.normal(0, 2.0, (m, n))
    return (np.clip(np.rint(dark_lines.mean(0)), 0, 65535).astype(np.uint16),
            np.clip(np.rint(bright.mean(0)), 0, 65535).astype(np.uint16))


def iter_fillet_pass(layout: FilletLayout, rig, seed: int = 0, block: int = 512, optics: StripeOptics | None = None,
                     spectrum: Spectrum | None = None, windows: bool = False) -> Iterator[dict[str, Any]]:
    """Render the pass block by block (live simulator).

    Yields dicts with ``k0``, ``k1``, ``xray`` (uint16 (nt, n_pixels)),
    ``profiles`` {camera: (row float32 (nt, width), amp uint8 (nt, width))} and,
    with ``windows``, ``windows`` {camera: (window uint8 (nt, width, W), row0
    int32 (nt, width))}.  The first item (``k0 == k1 == 0``) carries the
    references ``dark`` and ``bright`` (uint16 (n_pixels,)).
    """
    rng = np.random.default_rng(seed)
    optics = optics or StripeOptics()
    gain, dark = _fixed_pattern(rig.xray, rng)
    d_ref, b_ref = _references(rig.xray, gain, dark, rng)
    yield {"k0": 0, "k1": 0, "dark": d_ref, "bright": b_ref}
    cams = {n: _CameraStripe(s, rig.belt_x_range, optics.sample_mm, rig.laser) for n, s in rig.ccds.items()}
    for k0 in range(0, layout.n_ticks, block):
        k1 = min(layout.n_ticks, k0 + block)
        xr = render_xray_lines(layout, rig.xray, k0, k1, rng, spectrum, gain, dark)
        st = render_stripe_windows(layout, rig, k0, k1, seed=int(rng.integers(2 ** 31)), optics=optics, cams=cams,
                                   want_windows=windows)
        item = {"k0": k0, "k1": k1, "xray": xr["adu"],
                "profiles": {n: (d["profile_row"], d["profile_amp"]) for n, d in st.items()}}
        if windows:
            item["windows"] = {n: (d["window"], d["row0"]) for n, d in st.items()}
        yield item


def simulate_fillets(writer, twin, n_fillets: int, rng: np.random.Generator | None = None,
                     progress: Callable[[int, int], None] | None = None, *, segment: str = "fillets",
                     layout_kwargs: dict | None = None, optics: StripeOptics | None = None,
                     spectrum: Spectrum | None = None, drop_lines: list | None = None,
                     drop_frames: dict | None = None) -> dict[str, Any]:
    """Simulate ``n_fillets`` fillets crossing the rig into a ``"profiles"`` segment of a recording.

    Called by ``foodvision rig simulate --fillets K`` after the calibration pass
    (:func:`foodvision.sim.twin.simulate_recording`).

    Parameters
    ----------
    writer : foodvision.io.recording.RecordingWriter
        The open recording; a segment ``segment`` of kind ``"profiles"`` is
        added (layout in ``docs/recording.md``, "Fillet pass") and the truth
        goes to ``fillets_truth.json`` in the recording (never read by the pipeline).
    twin : foodvision.sim.twin.RigTwin
        The twin: true geometry, detector fixed pattern, noise.
    n_fillets : int
        Number of fillets (>= 1).
    rng : numpy.random.Generator, optional
        Randomness of the layout and the noise (default ``twin.rng``).
    progress : callable(done, total), optional
        Called after every block with units of the whole simulation (the
        calibration ticks already written plus one unit per fillet passed).
    segment : str
        Segment name.
    layout_kwargs : dict, optional
        Passed to :func:`make_layout`.
    drop_lines : list of int, optional
        Segment ticks whose X-ray line is recorded as dropped (zeros), to
        exercise the pipeline's error path.
    drop_frames : dict camera -> list of int, optional
        Segment ticks whose stripe profile of that camera is recorded as missing.

    Returns
    -------
    dict
        ``segment``, ``n_fillets``, ``n_ticks``, ``n_contaminants`` per category, ``seconds``.
    """
    import tifffile

    t0 = time.perf_counter()
    if int(n_fillets) < 1:
        raise ValueError(f"n_fillets must be >= 1, got {n_fillets}")
    rng = rng if rng is not None else twin.rng
    rig = twin.rig
    kw = {"belt_x_range": tuple(rig.belt_x_range), "pitch_mm": rig.pitch_mm}
    kw.update(layout_kwargs or {})
    layout = make_layout(rng, n_fillets, **kw)
    nt = layout.n_ticks
    n = rig.xray.n_pixels
    entry = {"name": segment, "kind": "profiles", "first_tick": 0, "n_ticks": nt,
             "format_version": FILLET_FORMAT_VERSION, "n_pixels": n,
             "xray": f"{segment}/xray.tif", "xray_dark": f"{segment}/xray_dark.tif",
             "xray_bright": f"{segment}/xray_bright.tif",
             "profiles": {c: {"row": f"{segment}/profile_{c}_row.npy", "amp": f"{segment}/profile_{c}_amp.npy",
                              "width": sp.width, "height": sp.height} for c, sp in rig.ccds.items()},
             "row_scale": ROW_SCALE, "row_missing": ROW_MISSING,
             "meta": {"scene": "fillets", "n_fillets": int(n_fillets)}}
    # add_segment_entry closes an open frames segment first; encoder ticks continue after it
    folder = writer.add_segment_entry(entry)
    me = writer.manifest["segments"][-1]
    first = max([int(sg["first_tick"]) + int(sg["n_ticks"]) for sg in writer.manifest["segments"][:-1]], default=0)
    me["first_tick"] = first
    me["dropped_lines"] = sorted(int(t) + first for t in (drop_lines or []))
    me["dropped_frames"] = {c: sorted(int(t) + first for t in v) for c, v in (drop_frames or {}).items()}
    done_units = first
    total_units = first + int(n_fillets)
    det = twin.detector
    dark_ref, bright_ref = twin.xray_references()
    tifffile.imwrite(folder / "xray_dark.tif", dark_ref[None], photometric="minisblack")
    tifffile.imwrite(folder / "xray_bright.tif", bright_ref[None], photometric="minisblack")
    xr_mm = tifffile.memmap(folder / "xray.tif", shape=(nt, n), dtype=np.uint16, photometric="minisblack")
    prof = {c: (np.lib.format.open_memmap(folder / f"profile_{c}_row.npy", mode="w+", dtype=np.uint16,
                                          shape=(nt, sp.width)),
                np.lib.format.open_memmap(folder / f"profile_{c}_amp.npy", mode="w+", dtype=np.uint8,
                                          shape=(nt, sp.width)))
            for c, sp in rig.ccds.items()}
    drop_l = set(int(t) for t in (drop_lines or []))
    drop_f = {c: set(int(t) for t in v) for c, v in (drop_frames or {}).items()}
    optics = optics or StripeOptics()
    cams = {c: _CameraStripe(sp, rig.belt_x_range, optics.sample_mm, rig.laser) for c, sp in rig.ccds.items()}
    ends = sorted(layout.tick_range(f, margin=0)[1] for f in layout.fillets)
    block = 512
    # the X-ray line and the four cameras of a block are rendered concurrently (numba kernels
    # release the GIL), each with its own generator, so the result does not depend on scheduling
    from concurrent.futures import ThreadPoolExecutor

    xr_rng = np.random.default_rng(rng.integers(2 ** 63))
    pool = ThreadPoolExecutor(max_workers=2)
    try:
        for k0 in range(0, nt, block):
            k1 = min(nt, k0 + block)
            st_seed = int(rng.integers(2 ** 31))
            fut = pool.submit(render_stripe_windows, layout, rig, k0, k1, st_seed, optics, cams, False)
            xr = render_xray_lines(layout, rig.xray, k0, k1, xr_rng, spectrum, gain_adu_px=det.gain,
                                   dark_px=det.dark)
            adu = xr["adu"]
            for t in drop_l:
                if k0 <= t < k1:
                    adu[t - k0] = 0
            xr_mm[k0:k1] = adu
            st = fut.result()
            for c, d in st.items():
                code = encode_rows(d["profile_row"])
                amp = d["profile_amp"]
                for t in drop_f.get(c, ()):
                    if k0 <= t < k1:
                        code[t - k0] = ROW_MISSING
                        amp[t - k0] = 0
                prof[c][0][k0:k1] = code
                prof[c][1][k0:k1] = amp
            if progress is not None:
                progress(done_units + sum(1 for e in ends if e <= k1), total_units)
    finally:
        pool.shutdown()
    xr_mm.flush()
    del xr_mm
    for a_, b_ in prof.values():
        a_.flush()
        b_.flush()
    prof.clear()
    truth = layout.truth(rig.xray)
    truth["segment"] = segment
    truth["first_tick"] = first
    writer.write_json("fillets_truth.json", truth)
    counts = {c: 0 for c in CATEGORIES}
    for f in layout.fillets:
        for c in f.contaminants:
            counts[c.category] += 1
    return {"segment": segment, "n_fillets": int(n_fillets), "n_ticks": nt, "n_contaminants": counts,
            "seconds": round(time.perf_counter() - t0, 2)}


#: Stripe rows are stored as uint16 in 1/ROW_SCALE pixel; ROW_MISSING marks a column without stripe.
ROW_SCALE = 64
ROW_MISSING = 65535


def encode_rows(row: np.ndarray) -> np.ndarray:
    """float rows (NaN: none) -> uint16 fixed point (1/64 px; 65535: none)."""
    r = np.asarray(row, dtype=np.float64)
    ok = np.isfinite(r) & (r >= 0) & (r < (ROW_MISSING - 1) / ROW_SCALE)
    out = np.full(r.shape, ROW_MISSING, np.uint16)
    out[ok] = np.rint(r[ok] * ROW_SCALE).astype(np.uint16)
    return out
