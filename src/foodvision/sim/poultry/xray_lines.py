"""X-ray lines of fillets crossing the fan beam: path lengths per material, polychromatic physics, detector noise.

Each detector pixel's ray (the true line-scan camera of the rig description)
is marched through the product's stacked height fields (surface, skin, fat,
the air gap of a fold; eq. 4.33-4.34 for a single-valued surface) and
intersected analytically with every contaminant ellipsoid (3 sub-rays per pixel
and 3 sub-slices per line for the small objects); a belt seam adds belt
material.  The mean photons absorbed per energy bin follow from the rig's
physics (:mod:`foodvision.sim.xray_physics`: SpekPy spectrum of the rig's tube,
xraydb attenuation of muscle, adipose, skin, bone, steel, glass, stone, PET and
the PU belt, GOS screen absorption); then scintillator blur of the mean,
Poisson statistics per energy bin of the energy-integrated signal, per-pixel
gain and dark fixed pattern, read noise, 16-bit ADU, as the rig description's
:class:`~foodvision.sim.rig.XraySpec` says.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

import foodvision.sim.poultry._kernels as K
from foodvision.sim.poultry._paths import accumulate_meat_paths, fillet_layer_paths
from foodvision.sim.poultry.phantom import FilletLayout

__all__ = ["true_path_lengths", "render_xray_lines"]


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
        accumulate_meat_paths(out, f, zs, src, dirs, pad_mm=0.0)
    return out


def render_xray_lines(layout: FilletLayout, xray_spec, k0: int, k1: int, rng: np.random.Generator,
                      spectrum=None, gain_adu_px=None, dark_px=None, noise: bool = True) -> dict[str, np.ndarray]:
    """Render X-ray lines for ticks [k0, k1).

    Parameters
    ----------
    layout : FilletLayout
    xray_spec : XraySpec
        True geometry and image formation of the rig's X-ray line; its physics parameters give the
        spectrum, attenuation and detector (:meth:`XraySpec.physics`).
    k0, k1 : int
        Tick range.
    rng : numpy.random.Generator
    spectrum : None
        Ignored (the spectrum is the rig's, ``XraySpec.kvp`` etc.); kept for callers of the hand-set twin.
    gain_adu_px, dark_px : ndarray, shape (n_pixels,), optional
        Fixed-pattern per-pixel gain (ADU per photon) and dark level (ADU), as
        the twin's :class:`~foodvision.sim.xray_render.XrayDetector` holds
        them (default: the spec's nominal values).
    noise : bool
        False: the noise-free mean signal (ADU as float64, no read noise).

    Returns
    -------
    dict
        ``adu`` uint16 (k1 - k0, n_pixels) (float64 without noise), ``transmission`` float (noise-free
        energy-integrated I/I0 before blur), ``meat_path`` (mm, central rays, surface to belt).
    """
    if int(k1) < int(k0):
        raise ValueError(f"k1 must be >= k0 (ticks [k0, k1)), got k0={k0}, k1={k1}")
    ph = xray_spec.physics()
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
    total = np.zeros((nt, n))
    layers = {m: np.zeros((nt, n)) for m in ("meat", "skin", "fat", "air")}
    extra = []  # (chords (nt, ss*ss, n), mu (K,)) of contaminants, replacing meat
    mu_meat = ph.mu("meat")
    for f in layout.fillets:
        sel, paths = fillet_layer_paths(f, zs, src, dirs)
        if sel is None:
            continue
        total[sel] = np.maximum(total[sel], paths["total"])
        for m in layers:
            if m in paths:
                layers[m][sel] += paths[m]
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
                    ch[csel, a * ss + b] = K.ellipsoid_chords(M, cen, np.ascontiguousarray(zsel + oz), src[0],
                                                              src[1], dsub)
            mu_c = c.fraction * ph.mu(c.material) + (1 - c.fraction) * mu_meat
            extra.append((ch, mu_c))
    seam = layout.seam_paths(zs, dirs) if hasattr(layout, "seam_paths") else None
    # polychromatic Beer-Lambert per energy bin through every material on the ray
    lam = np.broadcast_to(ph.flat, (nt, n, ph.flat.size)).copy()
    busy = total > 0
    if seam is not None:
        busy |= seam > 0
    mi, mj = np.nonzero(busy)
    if len(mi):
        lengths = {m: a[mi, mj] for m, a in layers.items() if m != "air" and a.any()}
        if seam is not None:
            lengths["belt"] = seam[mi, mj]
        lam[mi, mj] = ph.absorbed(lengths)
    if extra:
        hit = np.zeros((nt, n), bool)
        for ch, _ in extra:
            hit |= ch.max(axis=1) > 0
        ii, jj = np.nonzero(hit)
        if len(ii):
            base = -np.log(np.maximum(lam[ii, jj] / ph.flat, 1e-300))  # (H, K) attenuation without contaminants
            att = np.repeat(base[:, None, :], ss * ss, axis=1)  # (H, S, K)
            tot = np.zeros((len(ii), ss * ss))
            for ch, mu_c in extra:
                cc = ch[ii, :, jj]
                tot += cc
                att += cc[..., None] * mu_c
            # the bodies replace meat (never more than the ray's meat path)
            att -= np.minimum(tot, layers["meat"][ii, jj][:, None])[..., None] * mu_meat
            lam[ii, jj] = (np.exp(-att) * ph.flat).mean(axis=1)
    T = ph.transmission(lam)
    gain = np.full(n, float(xray_spec.gain_adu)) if gain_adu_px is None else np.asarray(gain_adu_px, float)
    dark_px = np.full(n, float(xray_spec.dark_adu)) if dark_px is None else np.asarray(dark_px, float)
    # as the twin's detector: scintillator blur of the expected signal, then photon noise per energy bin
    signal = ph.blurred_signal(lam, float(xray_spec.blur_sigma_px), rng, noise=noise)
    del lam
    if not noise:
        return {"adu": dark_px[None, :] + gain[None, :] * signal, "transmission": T, "meat_path": total}
    adu = dark_px[None, :] + gain[None, :] * signal + rng.normal(0, float(xray_spec.read_noise_adu), (nt, n))
    adu = np.clip(np.rint(adu), 0, 65535).astype(np.uint16)
    return {"adu": adu, "transmission": T, "meat_path": total}
