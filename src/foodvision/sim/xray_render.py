"""X-ray line rendering of the twin: fan-beam ray casting in the beam plane.

Each detector pixel integrates ``supersample`` rays across its width and
``n_slices`` slices of the beam along Z_w (``slice_mm``: belt travel during
one line and the detector aperture).  By default the rays are rendered with the
rig's physics (:mod:`foodvision.sim.xray_physics`: SpekPy spectrum, xraydb
attenuation of every material on the ray, GOS screen absorption, Poisson
statistics per energy bin of the energy-integrated signal); a transmission
callable given instead (e.g. :func:`beer_lambert` with the rig's
``mu_per_mm``) is scaled by the open beam's photon count.  The mean signal is
blurred (scintillator, Gaussian ``blur_sigma_px``) before the noise and converted
to 16-bit ADU with a per-pixel gain and dark fixed pattern that the flat-field
references remove.

Reference: *Machine Vision Technology for Food Quality and Safety Inspections* (dissertation), sections 4.3
and 4.5.1 (I = I0 exp(-int mu)).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from foodvision.sim.rig import XraySpec

__all__ = ["beer_lambert", "XrayDetector"]

Transmission = Callable[[Mapping[str, np.ndarray]], np.ndarray]


def beer_lambert(mu_per_mm: Mapping[str, float]) -> Transmission:
    """A transmission model ``exp(-sum_m mu_m L_m)`` for materials with linear attenuation ``mu_per_mm`` (1/mm)."""

    def transmission(path_lengths: Mapping[str, np.ndarray]) -> np.ndarray:
        total = None
        for m, L in path_lengths.items():
            if m not in mu_per_mm:
                raise KeyError(f"material '{m}' has no attenuation in the rig's xray.mu_per_mm "
                               f"(known: {sorted(mu_per_mm)}); add it or pass a transmission model")
            term = mu_per_mm[m] * np.asarray(L, dtype=np.float64)
            total = term if total is None else total + term
        if total is None:
            return None  # type: ignore[return-value]
        return np.exp(-total)

    return transmission


class XrayDetector:
    """The line-scan detector of the twin with its fixed-pattern gain and dark level.

    Parameters
    ----------
    spec : XraySpec
    rng : numpy.random.Generator
        Draws the fixed pattern once; photon and read noise use the generator passed to each call.
    """

    def __init__(self, spec: XraySpec, rng: np.random.Generator) -> None:
        self.spec = spec
        n = spec.n_pixels
        self.gain = spec.gain_adu * (1.0 + spec.gain_spread * rng.standard_normal(n))
        self.dark = spec.dark_adu + spec.dark_spread * rng.standard_normal(n)
        ss = max(1, int(spec.supersample))
        u = (np.arange(n)[:, None] + (np.arange(ss)[None, :] + 0.5) / ss - 0.5).reshape(-1)
        self._dirs = spec.ray_directions(u)
        self._ss = ss
        self._src = spec.source_xy()
        nsl = max(1, int(spec.n_slices))
        self._slices = ((np.arange(nsl) + 0.5) / nsl - 0.5) * spec.slice_mm
        self._bl = beer_lambert(spec.mu_per_mm)

    def _paths(self, scene, tick: int, pitch: float):
        z = -tick * pitch + self._slices
        return z, scene.xray_path_lengths(z, self._src, self._dirs)

    def transmission(self, scene, tick: int, pitch: float, transmission: Transmission | None = None) -> np.ndarray:
        """Noise-free transmitted fraction (n_pixels,) at ``tick`` (before blur)."""
        z, paths = self._paths(scene, tick, pitch)
        n = self.spec.n_pixels
        if not paths:
            return np.ones(n)
        if transmission is None:
            ph = self.spec.physics()
            lam = ph.absorbed(paths).reshape(len(z), n, self._ss, -1).mean(axis=(0, 2))
            return ph.transmission(lam)
        T = np.asarray(transmission(paths), dtype=np.float64).reshape(len(z), n, self._ss)
        return T.mean(axis=(0, 2))

    def _to_adu(self, photons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        adu = self.dark + self.gain * photons + rng.normal(0.0, self.spec.read_noise_adu, photons.shape)
        return np.clip(np.rint(adu), 0, 65535).astype(np.uint16)

    def line(self, scene, tick: int, pitch: float, rng: np.random.Generator,
             transmission: Transmission | None = None) -> np.ndarray:
        """One 16-bit line (n_pixels,) uint16 of ``scene`` at ``tick``."""
        ph = self.spec.physics()
        n = self.spec.n_pixels
        if transmission is None:
            z, paths = self._paths(scene, tick, pitch)
            lam = (ph.absorbed(paths).reshape(len(z), n, self._ss, -1).mean(axis=(0, 2)) if paths
                   else np.broadcast_to(ph.flat, (n, ph.flat.size)).copy())
        else:
            T = self.transmission(scene, tick, pitch, transmission)
            lam = T[:, None] * ph.flat[None, :]
        return self._to_adu(ph.blurred_signal(lam[None], float(self.spec.blur_sigma_px), rng)[0], rng)

    def references(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Dark and bright reference lines (uint16 (n_pixels,)), each the mean of ``n_reference_lines``."""
        k = max(1, int(self.spec.n_reference_lines))
        n = self.spec.n_pixels
        dark = np.mean([self._to_adu(np.zeros(n), rng) for _ in range(k)], axis=0)
        flat = self.spec.physics().flat_lines(k, n, rng)
        bright = np.mean([self._to_adu(flat[i], rng) for i in range(k)], axis=0)
        return np.rint(dark).astype(np.uint16), np.rint(bright).astype(np.uint16)
