"""The laser stripe of fillets on the belt as the rig's four CCDs see it: rows, occlusion, column windows.

For every CCD the stripe point ``(X, -h, Z_w)`` where the rig's laser sheet
(``rig.laser``; ``Z_w = 0``, the beam plane, by default, or offset and tilted,
``docs/rig.md``) meets the surface is visible when the segment to the camera's
optical centre stays above the surface (a camera does not see the far flank:
occlusion).  With a misaligned sheet a belt point is on the stripe at another
tick than in the X-ray beam: the registration delay the inspector must apply
(``docs/inspection.md``).  Visible points are projected with the true Tsai
camera; per CCD column the stripe row follows by interpolation
(:func:`render_stripe_rows`).

A column is imaged as a Gaussian profile (wider on meat, which scatters light
under its surface) with multiplicative speckle (log-normal with the mean and
variance of fully developed speckle averaged over ``speckle_looks`` looks, i.e.
contrast 1/sqrt(looks); Goodman, *Speckle Phenomena in Optics*, 2007) and read
noise.  What the twin records is what a 3-D smart camera outputs: per column
the sub-pixel stripe row (centre of gravity of the thresholded window, the
usual on-sensor estimator) and peak grey level; see ``docs/recording.md``
("Fillet pass").  :func:`render_stripe_windows` gives the raw windows as well
(live source, tests of the pipeline's own estimator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

import foodvision.sim.poultry._kernels as K
from foodvision.sim.poultry._paths import slice_extents
from foodvision.sim.poultry.phantom import Fillet, FilletLayout

__all__ = ["StripeOptics", "StripeCamera", "stripe_cameras", "render_stripe_rows", "render_stripe_windows"]

_NORMAL_TABLE = np.random.default_rng(20240601).standard_normal(1 << 12)  # small: stays in L1 cache
_NORMAL_TABLE_2 = np.random.default_rng(20240602).standard_normal(1 << 12)


@dataclass(frozen=True)
class StripeOptics:
    """How the laser stripe looks in a CCD column (immutable; vary it with :func:`dataclasses.replace`).

    ``albedo_meat`` / ``albedo_belt`` scale the rig's ``laser_peak`` grey level;
    ``sigma_meat_px`` / ``sigma_belt_px`` are the profile widths (meat scatters
    the light below its surface, so its stripe is wider); ``speckle_looks`` is
    the number of speckle looks per pixel (speckle contrast 1/sqrt(looks)); ``half``
    the half-height of a column window; ``threshold`` the on-sensor
    centre-of-gravity threshold as a fraction of the peak above background;
    ``background`` the dark grey level behind the laser filter; ``sample_mm``
    the spacing (mm) of the stripe samples along X_w.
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


class StripeCamera:
    """One CCD's view of the stripe, computed once per pass: its true camera and the bare-belt stripe.

    Parameters
    ----------
    spec : foodvision.sim.rig.CCDSpec
        The CCD of the rig description (true geometry).
    belt_x_range : (float, float)
        Lateral extent (mm, X_w) of the belt region.
    sample_mm : float
        Spacing (mm) of the stripe samples along X_w (> 0).
    laser : foodvision.sim.rig.LaserSpec, optional
        The rig's laser sheet (None: the sheet in the beam plane).

    Attributes
    ----------
    spec, cam, center, laser
        The CCD spec, its true :class:`~foodvision.camera.tsai.TsaiCamera`, its optical centre (world mm)
        and the sheet.
    belt_rows : ndarray, shape (width,)
        Sub-pixel stripe row per column on the bare belt (NaN: no stripe in that column).
    x_samples : ndarray
        The X_w samples (mm) of the belt stripe.
    x_lo, x_hi : float
        X_w range (mm) of belt stripe points the camera sees, widened by 5 mm (inf, -inf: none).
    """

    def __init__(self, spec, belt_x_range, sample_mm: float, laser=None) -> None:
        if not float(sample_mm) > 0:
            raise ValueError(f"sample_mm must be > 0 mm, got {sample_mm}; use e.g. StripeOptics().sample_mm (1.0)")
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
        K.rows_at_columns(np.where(ok, cols, np.nan), rows, ok, spec.width, out)
        self.belt_rows = out[0]
        self.x_samples = x
        seen = x[ok[0]]
        self.x_lo = float(seen.min()) - 5.0 if seen.size else np.inf
        self.x_hi = float(seen.max()) + 5.0 if seen.size else -np.inf


def stripe_cameras(rig, optics: StripeOptics | None = None) -> dict[str, StripeCamera]:
    """A :class:`StripeCamera` for every CCD of ``rig`` (the ``cams`` argument of the stripe renderers).

    Parameters
    ----------
    rig : foodvision.sim.rig.RigDescription
        Its ``ccds``, ``belt_x_range`` and ``laser`` (optional) are used.
    optics : StripeOptics, optional
        Its ``sample_mm`` sets the sample spacing (default ``StripeOptics()``).

    Returns
    -------
    dict
        ``{camera name: StripeCamera}`` in the order of ``rig.ccds``.
    """
    optics = optics or StripeOptics()
    laser = getattr(rig, "laser", None)
    return {n: StripeCamera(s, rig.belt_x_range, optics.sample_mm, laser) for n, s in rig.ccds.items()}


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

    Parameters
    ----------
    layout : FilletLayout
    rig : foodvision.sim.rig.RigDescription
        True geometry: ``ccds``, ``belt_x_range``, ``laser`` (optional).
    k0, k1 : int
        Tick range [k0, k1) (``k1 >= k0``).
    optics : StripeOptics, optional
        Default ``StripeOptics()``; only ``sample_mm`` matters here.
    cams : dict, optional
        :func:`stripe_cameras` of ``rig`` (computed when not given; pass it
        to render many blocks of one pass).

    Returns
    -------
    dict
        ``{camera: {"row": (nt, width) float (NaN: no stripe seen),
        "on_meat": (nt, width) bool}}`` with ``nt = k1 - k0``.
    """
    if int(k1) < int(k0):
        raise ValueError(f"k1 must be >= k0 (ticks [k0, k1)), got k0={k0}, k1={k1}")
    optics = optics or StripeOptics()
    laser = getattr(rig, "laser", None)
    aligned = _aligned(laser)
    cams = cams or stripe_cameras(rig, optics)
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
        _, xlo, xhi = slice_extents(f, zz if aligned else zz + 0.5 * (z_lo + z_hi), margin=0.0)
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
            K.rows_at_columns(pc, np.ascontiguousarray(pr), np.ascontiguousarray(vis), spec.width, blk)
            out[name]["row"][sel] = blk
            hm = np.zeros_like(blk)
            K.rows_at_columns(pc, np.ascontiguousarray(np.where(h > 0.2, 1.0, 0.0)), np.ascontiguousarray(vis),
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
    K.visible_along_sight(f.grid, f.params(), f.thickness + 0.5, px, py, pz, cw[0], cw[1], cz, 1.5, vis)
    return vis.reshape(X.shape)



def _column_optics(rig, name: str, on_meat: np.ndarray, optics: StripeOptics) -> tuple[np.ndarray, np.ndarray]:
    peak = float(rig.ccds[name].laser_peak)
    amp = np.where(on_meat, optics.albedo_meat * peak, optics.albedo_belt * peak) - optics.background
    sig = np.where(on_meat, optics.sigma_meat_px, optics.sigma_belt_px)
    return amp, sig


def render_stripe_windows(layout: FilletLayout, rig, k0: int, k1: int, seed: int = 0,
                          optics: StripeOptics | None = None, cams: dict | None = None,
                          want_windows: bool = True) -> dict[str, dict[str, np.ndarray]]:
    """Rendered stripe windows per CCD column (what a camera's region of interest holds).

    Parameters
    ----------
    layout : FilletLayout
    rig : foodvision.sim.rig.RigDescription
        True geometry and each CCD's ``laser_peak``, ``noise_sigma`` and ``height``.
    k0, k1 : int
        Tick range [k0, k1) (``k1 >= k0``).
    seed : int
        Seed of the speckle and read noise (each camera draws its own stream from it).
    optics : StripeOptics, optional
        Default ``StripeOptics()``.
    cams : dict, optional
        :func:`stripe_cameras` of ``rig``.
    want_windows : bool
        Also return the raw windows (``window``, ``row0``); otherwise only the
        smart camera's output is rendered, which is faster.

    Returns
    -------
    dict
        ``{camera: {"window": (nt, width, 2 half + 1) uint8, "row0": (nt,
        width) int32 (first row of the window, -1: nothing), "row_true": (nt,
        width) float (:func:`render_stripe_rows`), "on_meat": (nt, width) bool,
        "profile_row": (nt, width) float32 on-sensor centre of gravity (NaN:
        none), "profile_amp": (nt, width) uint8 peak grey level (0: none)}}``.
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
        K.render_columns(np.ascontiguousarray(tr["row"]), np.ascontiguousarray(amp), np.ascontiguousarray(sig),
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

