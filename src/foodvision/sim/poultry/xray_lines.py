"""X-ray lines of fillets crossing the fan beam: path lengths, beam-hardened transmission, detector noise.

Each detector pixel's ray (the true line-scan camera of the rig description)
is marched through the height field (the meat path from the surface to the
belt, eq. 4.33-4.34 for a single-valued surface) and intersected analytically
with every contaminant ellipsoid (3 sub-rays per pixel and 3 sub-slices per
line for the small objects); the transmission is polychromatic
(:func:`foodvision.sim.materials.transmission`, beam hardening), then Poisson
photon noise at ``xray.i0_photons``, scintillator blur, per-pixel gain and
dark fixed pattern, 16-bit ADU, exactly as the rig description's
:class:`~foodvision.sim.rig.XraySpec` says.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.ndimage import gaussian_filter1d

import foodvision.sim.poultry._kernels as K
from foodvision.sim.materials import Spectrum, mu_linear
from foodvision.sim.poultry._paths import accumulate_meat_paths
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
    if int(k1) < int(k0):
        raise ValueError(f"k1 must be >= k0 (ticks [k0, k1)), got k0={k0}, k1={k1}")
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
        if not accumulate_meat_paths(meat, f, zs, src, dirs):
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
                    ch[csel, a * ss + b] = K.ellipsoid_chords(M, cen, np.ascontiguousarray(zsel + oz), src[0],
                                                              src[1], dsub)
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

