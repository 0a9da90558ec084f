"""Poultry fillet phantoms on the belt: fillet height fields, contaminants, their layout and truth.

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

:class:`FilletLayout` implements the twin's scene protocol
(:mod:`foodvision.sim.scene`: ``surface_height``, ``xray_path_lengths``) and
writes the truth (``fillets_truth.json``) that no pipeline reads.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

import foodvision.sim.poultry._kernels as K
from foodvision.sim.poultry._paths import accumulate_meat_paths

__all__ = ["CATEGORIES", "SIZE_RANGES_MM", "FILLET_FORMAT_VERSION", "Contaminant", "Fillet", "FilletLayout",
           "make_fillet", "make_layout", "place_contaminant"]

#: Version of the fillet pass's segment entry and truth file (``docs/recording.md``, "Fillet pass").
FILLET_FORMAT_VERSION = 1

#: Contaminant categories (the keys of ``rig inspect``'s ``detection``).
CATEGORIES = ("bone", "metal", "glass", "stone", "plastic")

#: Size ranges (largest dimension, mm) of each category.
SIZE_RANGES_MM = {"bone": (1.0, 10.0), "metal": (0.5, 3.0), "glass": (1.0, 5.0), "stone": (2.0, 6.0),
                  "plastic": (2.0, 10.0)}

_GRID_MM = 0.5  # height-field grid spacing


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
        out = K.heights(self.grid, self.params(), np.ascontiguousarray(xb.ravel()),
                        np.ascontiguousarray(zb.ravel()))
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


def place_contaminant(rng: np.random.Generator, fillet: Fillet, category: str, size: float) -> Contaminant | None:
    """A contaminant of ``category`` and largest dimension ``size`` at a random pose inside ``fillet``.

    The shape, material and (for bone) calcified fraction are drawn as the
    table of the module docstring says; the orientation is uniform on SO(3),
    and the body is placed where the meat is thick enough for its bounding box
    to lie 0.3 mm under the surface and above the belt (20 tries).

    Parameters
    ----------
    rng : numpy.random.Generator
    fillet : Fillet
        The fillet in its final pose on the belt (scene mm).
    category : str
        One of :data:`CATEGORIES`.
    size : float
        Largest dimension, mm (> 0; :data:`SIZE_RANGES_MM` holds each category's usual range).

    Returns
    -------
    Contaminant or None
        None when no place in the fillet is thick enough; the caller decides
        whether to try again.  It is not added to ``fillet.contaminants``.
    """
    if category not in CATEGORIES:
        raise ValueError(f"category must be one of {CATEGORIES}, got {category!r}")
    if not (math.isfinite(float(size)) and float(size) > 0):
        raise ValueError(f"size must be a finite length > 0 mm, got {size!r}")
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
                category_weights: dict | None = None, max_per_fillet: int = 4) -> FilletLayout:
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
                c = place_contaminant(rng, f, cat, float(rng.uniform(lo, hi)))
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
            if not accumulate_meat_paths(meat, f, zs, src, dirs):
                continue
            for c in f.contaminants:
                ext = c.half_extent()
                csel = np.abs(zs - c.center[2]) <= ext[2]
                if not csel.any():
                    continue
                ch = np.zeros((M, N))
                ch[csel] = K.ellipsoid_chords(c.quadric(), np.asarray(c.center, float),
                                              np.ascontiguousarray(zs[csel]), src[0], src[1], dirs)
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

