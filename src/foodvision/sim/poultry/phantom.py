"""Poultry fillet phantoms on the belt: fillet height fields, contaminants, their layout and truth.

A fillet is a smooth, chicken-breast-like height field over the belt: a
tear-drop outline (length L 120-200 mm, width W 60-100 mm), a thickness profile
peaking at about 40 % of its length (maximum H 20-35 mm), a ``(1 - r^2)^p``
cross-section (p 0.75-1: the rim has a finite slope) that falls to zero at the rim, a curved mid-line and a few
percent of smooth random variation (a sum of random plane waves of 25-80 mm
wavelength).  Meat is ICRU-44 muscle.  Each fillet lies on the belt in a random pose (yaw in [0, 2 pi),
mirrored or not, lateral offset within the belt region), one after the other
along the belt with a random gap.

The realistic product mix (:func:`make_product`, the default of :func:`make_layout`) adds what real lines
see: two pieces touching or partly on top of each other, folds (the thin end doubled back on an air gap),
straight cut faces and steep rims, skin and adipose layers (stacked height fields: the X-ray path through
each layer is the difference of the paths below its bounding surfaces), thickness 2-40 mm, belt seams, and
elongated bone slivers besides compact fragments; each product's ``features`` record which (truth only).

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
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation

import foodvision.sim.poultry._kernels as K
from foodvision.sim.poultry._paths import fillet_layer_paths

__all__ = ["CATEGORIES", "SIZE_RANGES_MM", "FILLET_FORMAT_VERSION", "Contaminant", "Fillet", "FilletLayout",
           "make_fillet", "make_layout", "place_contaminant", "make_product", "PRODUCT_MIXES",
           "BONE_KINDS_REALISTIC", "KIND_SIZE_RANGES_MM", "THICKNESS_RANGE_MM"]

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
    skin_mm : float
        Skin on the top surface (vertical thickness, mm; 0: skinless).
    fat : ndarray or None
        Adipose layer under the skin (vertical thickness, mm, same grid), or None.
    gap_lo, gap_hi : ndarray or None
        Heights (mm) bounding the air gap of a fold (under the folded flap), or None.
    features : dict
        What the product has (truth only): ``fold``, ``overlap``, ``steep_edge``, ``skin``, ``fat``,
        ``thin`` (< 10 mm), ``pieces``; the layout adds ``on_seam``.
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
    skin_mm: float = 0.0
    fat: np.ndarray | None = None
    gap_lo: np.ndarray | None = None
    gap_hi: np.ndarray | None = None
    features: dict = field(default_factory=dict)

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
                width: float | None = None, thickness: float | None = None,
                cross_power: float | None = None) -> Fillet:
    """A random chicken-breast-like fillet (centred at the origin, yaw 0).

    Parameters
    ----------
    rng : numpy.random.Generator
    index : int
        Fillet number.
    length, width, thickness : float, optional
        Nominal dimensions (mm); random in 120-200, 60-100, 20-35 by default.
    cross_power : float, optional
        Exponent p of the ``(1 - r^2)^p`` cross-section (random in 0.75-1 by default; 0.2-0.5 gives steep
        rims).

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
    pcross = rng.uniform(0.75, 1.0) if cross_power is None else float(cross_power)
    if not 0.05 <= pcross <= 2.0:
        raise ValueError(f"cross_power must be within [0.05, 2], got {pcross}")
    cross = np.clip(1.0 - r2, 0.0, None) ** pcross  # finite rim slope (45-60 deg for 0.75-1)
    var = 1.0 + 0.05 * _smooth_field(rng, U, V)
    h = along * cross * var
    h = np.where((t > 0) & (t < 1), h, 0.0)
    h *= H / max(h.max(), 1e-9)
    if rng.random() < 0.5:  # mirror (left or right breast)
        h = h[:, ::-1]
    return Fillet(index=index, grid=np.ascontiguousarray(h, dtype=np.float64), u0=float(u[0]), v0=float(v[0]),
                  center_xz=(0.0, 0.0), yaw=0.0, length=L, width=W, thickness=float(h.max()))


#: Product mixes of :func:`make_layout`: ``"simple"`` (smooth single fillets, the first twin) and
#: ``"realistic"`` (folds, overlapping pieces, steep cut edges, skin and fat layers, 2-40 mm, belt seams,
#: elongated bones besides compact fragments).
PRODUCT_MIXES = ("simple", "realistic")

#: Shares of the bone kinds in the realistic mix (the simple mix: calcified and partial, half each).
BONE_KINDS_REALISTIC = {"bone_calcified": 0.35, "bone_partial": 0.35, "bone_elongated": 0.30}

#: Size ranges (largest dimension, mm) by contaminant kind where it differs from its category's.
KIND_SIZE_RANGES_MM = {"bone_elongated": (5.0, 20.0)}

#: Thickness range (mm) of the realistic mix's products (folded and overlapping included).
THICKNESS_RANGE_MM = (2.0, 40.0)


def _grid_axes(f: Fillet) -> tuple[np.ndarray, np.ndarray]:
    nv, nu = f.grid.shape
    return f.u0 + np.arange(nu) * _GRID_MM, f.v0 + np.arange(nv) * _GRID_MM


def _fold(rng: np.random.Generator, f: Fillet) -> None:
    """Fold the thin end of ``f`` back over its body (in place): a doubled flap on an air gap, a steep fold wall."""
    h = f.grid
    nv = h.shape[0]
    rows = np.nonzero(h.max(axis=1) > 0)[0]
    r0, r1 = int(rows[0]), int(rows[-1])
    i_f = int(r0 + rng.uniform(0.62, 0.8) * (r1 - r0))
    base = h.copy()
    base[i_f + 1:] = 0.0
    flap = np.zeros_like(h)
    src = np.arange(i_f + 1, min(nv, 2 * i_f + 1))
    flap[2 * i_f - src] = h[src]
    g = float(rng.uniform(0.3, 1.5))
    lifted = (flap > 0) & (base > 0)
    gap = np.where(lifted, g, 0.0)
    f.grid = np.ascontiguousarray(base + gap + flap)
    f.gap_lo = np.ascontiguousarray(base)
    f.gap_hi = np.ascontiguousarray(base + gap)
    f.features["fold"] = True
    f.features["fold_gap_mm"] = round(g, 3)


def _cut(rng: np.random.Generator, f: Fillet) -> None:
    """Trim ``f`` along a straight cut (in place): a vertical cut face of the local thickness."""
    u, v = _grid_axes(f)
    U, V = np.meshgrid(u, v)
    a = rng.uniform(0, 2 * np.pi)
    on = f.grid > 0
    proj = np.cos(a) * U + np.sin(a) * V
    lo, hi = np.percentile(proj[on], [60, 85])
    keep = proj <= rng.uniform(lo, hi)
    f.grid = np.ascontiguousarray(np.where(keep, f.grid, 0.0))
    f.features["steep_edge"] = True
    f.features["cut"] = True


def _overlap(rng: np.random.Generator, index: int) -> Fillet:
    """Two fillets touching or partly on top of each other, as one product (the second draped on the first)."""
    a = make_fillet(rng, index, thickness=float(rng.uniform(8.0, 20.0)))
    b = make_fillet(rng, index, length=float(rng.uniform(100.0, 160.0)), width=float(rng.uniform(50.0, 80.0)),
                    thickness=float(rng.uniform(8.0, 20.0)))
    ang = rng.uniform(-0.6, 0.6)
    # B's centre beside A's: along A's length by 55-95 % of the half lengths (touching ... half on top)
    share = rng.uniform(0.55, 0.95)
    dv = (a.length + b.length) / 2 * share * (1 if rng.random() < 0.5 else -1)
    du = rng.uniform(-0.25, 0.25) * a.width
    ca, sa = math.cos(ang), math.sin(ang)
    # composite grid covering both
    ub, vb = _grid_axes(b)
    cu = np.array([ub[0], ub[-1], ub[0], ub[-1]])
    cv = np.array([vb[0], vb[0], vb[-1], vb[-1]])
    bu = du + ca * cu - sa * cv
    bv = dv + sa * cu + ca * cv
    ua, va = _grid_axes(a)
    u0 = min(ua[0], bu.min()) - 1.0
    u1 = max(ua[-1], bu.max()) + 1.0
    v0 = min(va[0], bv.min()) - 1.0
    v1 = max(va[-1], bv.max()) + 1.0
    u = np.arange(u0, u1 + 1e-9, _GRID_MM)
    v = np.arange(v0, v1 + 1e-9, _GRID_MM)
    U, V = np.meshgrid(u, v)
    ha = map_coordinates(a.grid, [(V - a.v0) / _GRID_MM, (U - a.u0) / _GRID_MM], order=1, cval=0.0)
    # B's frame: (ub, vb) = R(-ang) ((U, V) - (du, dv))
    Ub = ca * (U - du) + sa * (V - dv)
    Vb = -sa * (U - du) + ca * (V - dv)
    hb = map_coordinates(b.grid, [(Vb - b.v0) / _GRID_MM, (Ub - b.u0) / _GRID_MM], order=1, cval=0.0)
    grid = np.ascontiguousarray(ha + hb)
    on = grid > 0
    f = Fillet(index=index, grid=grid, u0=float(u[0]), v0=float(v[0]), center_xz=(0.0, 0.0), yaw=0.0,
               length=float(V[on].max() - V[on].min()), width=float(U[on].max() - U[on].min()),
               thickness=float(grid.max()))
    f.features.update({"overlap": True, "pieces": 2, "overlap_mm2": float(((ha > 0) & (hb > 0)).sum() * _GRID_MM ** 2)})
    return f


def _smooth_patch(rng: np.random.Generator, f: Fillet) -> np.ndarray:
    u, v = _grid_axes(f)
    U, V = np.meshgrid(u, v)
    return np.clip(0.5 + 0.6 * _smooth_field(rng, U, V, n=3), 0.0, 1.0)


def make_product(rng: np.random.Generator, index: int = 0, mix: str = "realistic") -> Fillet:
    """One product of the mix: a fillet, possibly folded, cut, overlapping another, with skin and fat.

    Parameters
    ----------
    rng : numpy.random.Generator
    index : int
    mix : str
        ``"simple"``: :func:`make_fillet` (smooth, 20-35 mm).  ``"realistic"``: 20 % two pieces touching or
        partly on top of each other, 20 % folded (the thin end doubled back on a 0.3-1.5 mm air gap), 25 % of
        the others trimmed by a straight cut (a vertical cut face), 25 % with steep rims (cross-section
        exponent 0.2-0.5); thickness 2-40 mm (15 % thin pieces of 2-10 mm); skin 1-1.8 mm on half of them,
        an adipose layer of up to 1.5-5 mm on 40 %.  ``features`` records which.

    Returns
    -------
    Fillet
        Centred at the origin, yaw 0.
    """
    if mix not in PRODUCT_MIXES:
        raise ValueError(f"mix must be one of {PRODUCT_MIXES}, got {mix!r}")
    if mix == "simple":
        return make_fillet(rng, index)
    kind = rng.choice(["plain", "fold", "overlap"], p=[0.6, 0.2, 0.2])
    if kind == "overlap":
        f = _overlap(rng, index)
    else:
        steep = rng.random() < 0.25
        thin = rng.random() < 0.15
        H = rng.uniform(2.0, 10.0) if thin else rng.uniform(10.0, 40.0 if kind == "plain" else 22.0)
        f = make_fillet(rng, index, thickness=float(H), cross_power=float(rng.uniform(0.2, 0.5)) if steep else None)
        if steep:
            f.features["steep_edge"] = True
        if kind == "fold" and H >= 6.0:
            _fold(rng, f)
        elif rng.random() < 0.25:
            _cut(rng, f)
    if rng.random() < 0.5:
        f.skin_mm = float(rng.uniform(1.0, 1.8))
        f.features["skin"] = True
    if rng.random() < 0.4:
        fat = rng.uniform(1.5, 5.0) * _smooth_patch(rng, f)
        f.fat = np.ascontiguousarray(np.minimum(fat, 0.4 * np.maximum(f.grid - f.skin_mm, 0.0)))
        f.features["fat"] = True
        f.features["fat_max_mm"] = round(float(f.fat.max()), 3)
    if f.grid.max() > THICKNESS_RANGE_MM[1]:  # keep 2-40 mm (scales layers and gap alike)
        k = THICKNESS_RANGE_MM[1] / float(f.grid.max())
        f.grid = np.ascontiguousarray(f.grid * k)
        for name in ("fat", "gap_lo", "gap_hi"):
            if getattr(f, name) is not None:
                setattr(f, name, np.ascontiguousarray(getattr(f, name) * k))
    f.thickness = float(f.grid.max())
    for key in ("fold", "overlap", "steep_edge", "skin", "fat"):
        f.features.setdefault(key, False)
    f.features.setdefault("pieces", 1)
    f.features["thin"] = f.thickness < 10.0
    return f


def place_contaminant(rng: np.random.Generator, fillet: Fillet, category: str, size: float,
                      kind: str | None = None) -> Contaminant | None:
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
    if kind not in (None, "bone_calcified", "bone_partial", "bone_elongated") or (kind and category != "bone"):
        raise ValueError(f"kind must be None or, for bone, one of 'bone_calcified', 'bone_partial', "
                         f"'bone_elongated'; got {kind!r} for category {category!r}")
    want = kind
    kind = category
    fraction = 1.0
    material = {"bone": "bone", "metal": "steel", "glass": "glass", "stone": "stone", "plastic": "plastic"}[category]
    elongated = False
    if want == "bone_elongated":
        # rib / wishbone slivers and pin-bone needles: 0.3-1 mm thick, lying roughly flat in the meat
        kind, fraction = "bone_elongated", float(rng.uniform(0.7, 1.0))
        d = float(rng.uniform(0.3, 1.0))
        axes = [size / 2, d / 2, d * float(rng.uniform(1.0, 1.8)) / 2]
        elongated = True
    elif category == "bone" and want is not None:
        kind = want
        fraction = float(rng.uniform(0.75, 1.0)) if want == "bone_calcified" else float(rng.uniform(0.4, 0.7))
        d = max(0.5, size * rng.uniform(0.2, 0.45))
        axes = [size / 2, d / 2, max(0.5, size * rng.uniform(0.2, 0.45)) / 2]
    elif category == "bone":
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
    if elongated:  # long axis within 20 degrees of the belt plane, any yaw; a random roll about it
        yaw, tilt, roll = rng.uniform(0, 2 * np.pi), rng.uniform(-0.35, 0.35), rng.uniform(0, 2 * np.pi)
        Q = Rotation.from_euler("yzx", [yaw, tilt, roll]).as_matrix()
    else:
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
                category_weights: dict | None = None, max_per_fillet: int = 4, product_mix: str = "realistic",
                seam_spacing_mm=(1500.0, 3000.0)) -> FilletLayout:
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
    max_per_fillet : int
        Most contaminants in one product.
    product_mix : str
        ``"realistic"`` (default): :func:`make_product`'s mix (folds, overlaps, cut edges, skin and fat,
        2-40 mm), bone kinds by :data:`BONE_KINDS_REALISTIC` (elongated slivers 5-20 mm long), belt seams
        (1 mm of extra belt material over 12 mm, every ``seam_spacing_mm``).  ``"simple"``: smooth
        single fillets, compact bone only, no seams (the layouts of the first twin, draw for draw).
    seam_spacing_mm : (float, float)
        Range of the belt length between seams (realistic mix).

    Returns
    -------
    FilletLayout
    """
    if product_mix not in PRODUCT_MIXES:
        raise ValueError(f"product_mix must be one of {PRODUCT_MIXES}, got {product_mix!r}")
    realistic = product_mix == "realistic"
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
        f = make_product(rng, i, "realistic") if realistic else make_fillet(rng, i)
        f.yaw = float(rng.uniform(0, 2 * np.pi))
        if realistic and max(f.length, f.width) > 0.8 * (x_hi - x_lo):  # a long product lies along the belt
            f.yaw = float((np.pi if rng.random() < 0.5 else 0.0) + rng.uniform(-0.3, 0.3)
                          + (np.pi / 2 if f.width > f.length else 0.0))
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
                kind = None
                if realistic and cat == "bone":
                    kinds = list(BONE_KINDS_REALISTIC)
                    kind = kinds[int(rng.choice(len(kinds), p=list(BONE_KINDS_REALISTIC.values())))]
                lo, hi = KIND_SIZE_RANGES_MM.get(kind, SIZE_RANGES_MM[cat])
                c = place_contaminant(rng, f, cat, float(rng.uniform(lo, hi)), kind=kind)
                if c is not None:
                    f.contaminants.append(c)
        fillets.append(f)
    n_ticks = int(math.ceil((-z_cursor + start_mm) / pitch_mm))
    seams = []
    if realistic:
        z = -start_mm - rng.uniform(0.0, seam_spacing_mm[1])
        while z > z_cursor:
            seams.append({"z": float(z), "length_mm": 12.0, "extra_mm": 1.0})
            z -= rng.uniform(*seam_spacing_mm)
        for f in fillets:
            _, _, z0, z1 = f.bbox_xz()
            f.features["on_seam"] = any(z0 - 6.0 <= sm["z"] <= z1 + 6.0 for sm in seams)
    return FilletLayout(fillets=fillets, pitch_mm=pitch_mm, n_ticks=n_ticks, seams=seams)


@dataclass
class FilletLayout:
    """Fillets on the belt and the number of ticks of their pass.

    A scene point (x, y, z) lies in the beam plane at tick ``k = -z / pitch``.
    """

    fillets: list
    pitch_mm: float
    n_ticks: int
    seams: list = field(default_factory=list)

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
        lay = {m: np.zeros((M, N)) for m in ("meat", "fat", "skin")}
        other: dict[str, np.ndarray] = {}
        for f in self.fillets:
            sel, paths = fillet_layer_paths(f, zs, src, dirs)
            if sel is None:
                continue
            for m in lay:
                if m in paths:
                    lay[m][sel] += paths[m]
            for c in f.contaminants:
                ext = c.half_extent()
                csel = np.abs(zs - c.center[2]) <= ext[2]
                if not csel.any():
                    continue
                ch = np.zeros((M, N))
                ch[csel] = K.ellipsoid_chords(c.quadric(), np.asarray(c.center, float),
                                              np.ascontiguousarray(zs[csel]), src[0], src[1], dirs)
                lay["meat"] -= c.fraction * ch
                other[c.material] = other.get(c.material, 0.0) + c.fraction * ch
        out = {m: np.clip(a, 0.0, None) for m, a in lay.items() if (a > 0).any()}
        seam = self.seam_paths(zs, dirs)
        if seam is not None:
            out["belt"] = seam
        out.update(other)
        return out

    def seam_paths(self, zs, dirs) -> np.ndarray | None:
        """Extra belt path (mm) of each ray at each slice where a belt seam crosses it, shape (M, N), or None."""
        if not self.seams:
            return None
        zs = np.asarray(zs, float).ravel()
        dy = np.abs(np.asarray(dirs, float)[:, 1])
        out = np.zeros((zs.size, dy.size))
        for sm in self.seams:
            on = np.abs(zs - sm["z"]) <= sm["length_mm"] / 2
            if on.any():
                out[on] += sm["extra_mm"] / dy[None, :]
        return out if out.any() else None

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
                                   "thickness": f.thickness, "contaminants": cs,
                                   "skin_mm": f.skin_mm, "features": dict(f.features)})
        out["seams"] = [dict(sm, tick=-sm["z"] / self.pitch_mm) for sm in self.seams]
        return out

