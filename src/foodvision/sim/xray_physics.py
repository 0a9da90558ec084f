"""The twin's X-ray image formation from :mod:`foodvision.physics`: spectra, attenuation, detector.

:class:`TwinPhysics` turns the physics parameters of a rig's :class:`~foodvision.sim.rig.XraySpec`
(tube voltage and current, filtration, line time, source-detector distance from the line-scan
geometry, pixel, GOS screen, TDI stages, belt) into a :class:`~foodvision.physics.RigPhysics` and
renders rays: the mean photons absorbed in the screen per energy bin behind every material on the
ray (polychromatic Beer-Lambert, beam hardening from the spectrum), and the energy-integrated
signal with Poisson statistics per energy bin.

The signal is expressed in *mean-energy photons*: ``S = sum_k E_k n_k / E_flat`` with ``E_flat`` the
mean absorbed energy of the open beam (through the belt), so that the flat field is, on average,
the number of photons absorbed per pixel and line and ``XraySpec.gain_adu`` stays ADU per photon.

Material names of the twin (``sim.poultry``, the calibration model) map to the physics library's
materials by :data:`TWIN_MATERIALS`.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from foodvision.physics.detector import DetectorModel, RigPhysics, photons_per_pixel_line
from foodvision.physics.materials import linear_attenuation
from foodvision.physics.spectrum import TubeSpectrum
from foodvision.sim import _xray_kernels as _XK

__all__ = ["TWIN_MATERIALS", "TwinPhysics", "twin_physics"]

#: Twin material name -> :data:`foodvision.physics.materials.MATERIALS` name.
TWIN_MATERIALS = {"meat": "muscle", "muscle": "muscle", "fat": "adipose", "adipose": "adipose", "skin": "skin",
                  "bone": "bone_cortical", "bone_cortical": "bone_cortical", "bone_partial": "bone_partial",
                  "steel": "stainless_316", "stainless_316": "stainless_316", "glass": "glass_soda_lime",
                  "glass_soda_lime": "glass_soda_lime", "stone": "granite", "granite": "granite",
                  "limestone": "limestone", "plastic": "pet", "pet": "pet", "pvc": "pvc", "pom": "pom",
                  "belt": "belt_pu", "belt_pu": "belt_pu", "acrylic": "pmma", "pmma": "pmma", "air": None}

_NOISE_MODELS = ("poisson", "gaussian")


class TwinPhysics:
    """Ray rendering of one rig's X-ray line (spectrum, materials, detector).

    Parameters
    ----------
    spec : XraySpec
        The rig's X-ray description; its physics fields are read once.

    Attributes
    ----------
    rig : RigPhysics
        Tube, geometry, timing and detector.
    energies : ndarray, shape (K,)
        Energy bin centres (keV) with a non-negligible share of the absorbed energy.
    flat : ndarray, shape (K,)
        Mean absorbed photons per bin of the open beam (through the belt), per pixel and line.
    e_flat : float
        Mean absorbed energy of the open beam (keV): the unit of the signal.
    """

    def __init__(self, spec) -> None:
        self.spec = spec
        noise = getattr(spec, "photon_noise", "poisson")
        if noise not in _NOISE_MODELS:
            raise ValueError(f"xray.photon_noise must be one of {_NOISE_MODELS}, got {noise!r}")
        self.noise = noise
        self.rig = rig_physics(spec)
        e = self.rig.spectrum.energies_kev
        n = self.rig.absorbed_photons()
        belt = float(getattr(spec, "belt_mm", 0.0) or 0.0)
        if belt > 0:
            n = n * np.exp(-linear_attenuation("belt_pu", e) * belt)
        keep = (n * e) > 1e-5 * float(np.sum(n * e))
        self.energies = e[keep]
        flat = n[keep]
        i0 = getattr(spec, "i0_photons", None)
        if i0 is not None:  # an explicit photon count scales the spectrum (rig files of the hand-set twin)
            flat = flat * (float(i0) / float(flat.sum()))
        self.flat = flat
        self.e_flat = float(np.sum(flat * self.energies) / flat.sum())
        self._mu: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------------ attenuation
    def mu(self, material: str) -> np.ndarray:
        """Linear attenuation (1/mm) per energy bin of a twin material name, shape (K,)."""
        if material not in self._mu:
            if material not in TWIN_MATERIALS:
                raise KeyError(f"material {material!r} has no physics material; known: {sorted(TWIN_MATERIALS)}")
            name = TWIN_MATERIALS[material]
            self._mu[material] = (np.zeros_like(self.energies) if name is None
                                  else linear_attenuation(name, self.energies))
        return self._mu[material]

    def absorbed(self, lengths) -> np.ndarray:
        """Mean absorbed photons per energy bin behind path lengths ``lengths`` (mapping name -> mm).

        Returns an array of shape ``S + (K,)`` with ``S`` the broadcast shape of the lengths
        (the belt of the flat field is already included).
        """
        att = None
        for m, L in lengths.items():
            a = np.asarray(L, np.float64)[..., None] * self.mu(m)
            att = a if att is None else att + a
        if att is None:
            return self.flat.copy()
        np.negative(att, out=att)
        np.exp(att, out=att)
        att *= self.flat
        return att

    def transmission(self, lam: np.ndarray) -> np.ndarray:
        """Noise-free energy-integrated transmission ``S / S_flat`` of mean absorbed photons ``lam`` (.., K)."""
        return (np.asarray(lam) @ self.energies) / float(self.flat @ self.energies)

    # ------------------------------------------------------------------ signal
    def signal(self, lam: np.ndarray, rng: np.random.Generator, noise: bool = True) -> np.ndarray:
        """Energy-integrated signal (mean-energy photons) of mean absorbed photons ``lam`` (..., K).

        ``poisson``: ``n_k ~ Poisson(lam_k)`` per bin, ``S = sum_k E_k n_k / E_flat``; ``gaussian``: a normal
        draw with the same mean and variance (``sum E^2 lam / E_flat^2``), for fast what-if runs.
        """
        lam = np.asarray(lam, np.float64)
        if not noise:
            return lam @ (self.energies / self.e_flat)
        if self.noise == "poisson":
            return rng.poisson(lam).astype(np.float64) @ (self.energies / self.e_flat)
        w = self.energies / self.e_flat
        mean = lam @ w
        sd = np.sqrt(lam @ (w * w))
        return mean + sd * rng.standard_normal(mean.shape)

    def blurred_signal(self, lam: np.ndarray, blur_sigma_px: float, rng: np.random.Generator,
                       noise: bool = True) -> np.ndarray:
        """:meth:`signal` of ``lam`` (nt, n, K) after a Gaussian screen blur of the mean along the pixels."""
        lam = np.ascontiguousarray(lam, dtype=np.float64)
        if lam.ndim != 3 or lam.shape[-1] != self.energies.size:
            raise ValueError(f"lam must have shape (lines, pixels, {self.energies.size}), got {lam.shape}")
        s = float(blur_sigma_px)
        if s > 0:
            h = max(1, int(math.ceil(4.0 * s)))
            x = np.arange(-h, h + 1, dtype=np.float64)
            taps = np.exp(-0.5 * (x / s) ** 2)
            taps /= taps.sum()
        else:
            taps = np.ones(1)
        w = self.energies / self.e_flat
        if self.noise == "gaussian" or not noise:
            from scipy.ndimage import correlate1d

            mean = correlate1d(lam @ w, taps, axis=1, mode="nearest")
            if not noise:
                return mean
            var = correlate1d(lam @ (w * w), taps, axis=1, mode="nearest")
            return mean + np.sqrt(np.maximum(var, 0.0)) * rng.standard_normal(mean.shape)
        return _XK.blurred_poisson_signal(lam, np.ascontiguousarray(w), taps, int(rng.integers(2 ** 31)), True)

    def flat_lines(self, m: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """``m`` open-beam lines of ``n`` pixels (signal units), shape (m, n)."""
        return self.signal(np.broadcast_to(self.flat, (m, n, self.flat.size)), rng)

    def photons(self) -> dict:
        """Photon budget per pixel and line (:func:`foodvision.physics.photons_per_pixel_line`) plus the twin's.

        Adds ``absorbed_through_belt`` (the flat field's mean absorbed photons), ``equivalent_quanta_through_belt``
        and ``mean_absorbed_kev_through_belt``.
        """
        d = photons_per_pixel_line(self.rig)
        f, e = self.flat, self.energies
        d.update({"absorbed_through_belt": float(f.sum()),
                  "equivalent_quanta_through_belt": float(np.sum(f * e) ** 2 / np.sum(f * e * e)),
                  "mean_absorbed_kev_through_belt": self.e_flat,
                  "belt_mm": float(getattr(self.spec, "belt_mm", 0.0) or 0.0),
                  "photon_count_override": getattr(self.spec, "i0_photons", None)})
        return d


def rig_physics(spec) -> RigPhysics:
    """The :class:`~foodvision.physics.RigPhysics` of an :class:`~foodvision.sim.rig.XraySpec`.

    The source-detector distance is the line-scan geometry's ``f * pixel_mm``.
    """
    sdd = float(spec.f) * float(spec.pixel_mm)
    if not (math.isfinite(sdd) and sdd > 0):
        raise ValueError(f"xray f * pixel_mm (source-detector distance) must be > 0 mm, got {sdd}")
    inherent = (("Be", float(spec.window_be_mm)),) if spec.window_be_mm > 0 else ()
    added = (("Al", float(spec.filter_al_mm)),) if spec.filter_al_mm > 0 else ()
    spectrum = TubeSpectrum(kvp=float(spec.kvp), anode_angle_deg=float(spec.anode_angle_deg), target=spec.target,
                            inherent=inherent, added=added, dk_kev=float(spec.energy_bin_kev))
    det = DetectorModel(scintillator=spec.scintillator, thickness_mm=float(spec.scintillator_mm),
                        fill_density=float(spec.scintillator_fill), pixel_mm=float(spec.pixel_mm),
                        tdi_stages=int(spec.tdi_stages))
    return RigPhysics(spectrum=spectrum, tube_current_ma=float(spec.tube_current_ma),
                      line_time_ms=float(spec.line_time_ms), source_detector_mm=sdd, detector=det)


def _key(spec) -> tuple:
    return (spec.f, spec.pixel_mm, spec.kvp, spec.anode_angle_deg, spec.target, spec.window_be_mm, spec.filter_al_mm,
            spec.energy_bin_kev, spec.scintillator, spec.scintillator_mm, spec.scintillator_fill, spec.tdi_stages,
            spec.tube_current_ma, spec.line_time_ms, spec.belt_mm, spec.i0_photons, spec.photon_noise)


@functools.lru_cache(maxsize=32)
def _cached(key: tuple, spec) -> TwinPhysics:
    return TwinPhysics(spec)


def twin_physics(spec) -> TwinPhysics:
    """The (cached) :class:`TwinPhysics` of an ``XraySpec`` (one per distinct set of physics parameters)."""
    return _cached(_key(spec), _Frozen(spec))


class _Frozen:
    """A hashable snapshot of the spec's attributes (XraySpec is a mutable dataclass)."""

    def __init__(self, spec) -> None:
        self.__dict__.update(vars(spec))

    def __hash__(self) -> int:
        return hash(_key(self))

    def __eq__(self, other) -> bool:
        return isinstance(other, _Frozen) and _key(self) == _key(other)
