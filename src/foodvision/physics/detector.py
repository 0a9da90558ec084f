"""The line detector and the rig's photon budget: scintillator absorption, energy integration, noise.

A line-scan X-ray detector of the kind food lines use is a row of photodiodes under a scintillator screen
(Gd2O2S:Tb "GOS" or CsI:Tl).  Per pixel and line it absorbs a Poisson number of photons in each energy bin,
``n_k ~ Poisson(N_k eta_k T_k)`` with ``N_k`` the incident photons (tube current x line time x SpekPy's
fluence per mAs at the source-detector distance x pixel area), ``eta_k = 1 - exp(-mu_scint(E_k) d)`` the
screen's absorption and ``T_k`` the object's transmission; the signal integrates energy,
``ADU = offset + gain sum_k E_k n_k + read noise`` (K-fluorescence escape and the screen's optical
(Swank) noise are neglected).  Time-delay integration over ``tdi_stages`` rows multiplies the photons and
adds one read noise per stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from foodvision.physics.beam import transmitted_spectrum
from foodvision.physics.materials import get_material, linear_attenuation
from foodvision.physics.spectrum import TubeSpectrum

__all__ = ["DetectorModel", "RigPhysics", "photons_per_pixel_line"]


def _pos(value, name, unit, allow_zero=False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (math.isfinite(v) and (v >= 0 if allow_zero else v > 0)):
        raise ValueError(f"{name} must be {'>=' if allow_zero else '>'} 0 {unit}, got {value!r}")
    return v


@dataclass(frozen=True)
class DetectorModel:
    """A scintillator line detector.

    Attributes
    ----------
    scintillator : str
        Screen material, a name of :data:`~foodvision.physics.materials.MATERIALS` (``"gos"``, ``"csi"``).
    thickness_mm : float
        Screen thickness (mm); 0.8 mm GOS is a typical value.
    fill_density : float
        Fraction of the bulk density in the screen (1 for a ceramic, ~0.5 for a powder phosphor), (0, 1].
    pixel_mm : float
        Pixel pitch at the detector (mm); pixels are square.
    tdi_stages : int
        Time-delay-integration rows summed per line (1: a single line).
    gain_adu_per_kev : float
        ADU per keV absorbed.
    offset_adu, read_noise_adu : float
        Dark offset and read noise (ADU rms, per stage).
    full_scale_adu : float
        Saturation of the output.
    """

    scintillator: str = "gos"
    thickness_mm: float = 0.8
    fill_density: float = 1.0
    pixel_mm: float = 0.4
    tdi_stages: int = 1
    gain_adu_per_kev: float = 0.05
    offset_adu: float = 200.0
    read_noise_adu: float = 2.0
    full_scale_adu: float = 65535.0

    def __post_init__(self) -> None:
        get_material(self.scintillator)
        object.__setattr__(self, "thickness_mm", _pos(self.thickness_mm, "thickness_mm", "mm"))
        fd = _pos(self.fill_density, "fill_density", "")
        if fd > 1:
            raise ValueError(f"fill_density must be in (0, 1] (fraction of the bulk density), got {fd}")
        object.__setattr__(self, "pixel_mm", _pos(self.pixel_mm, "pixel_mm", "mm"))
        if isinstance(self.tdi_stages, bool) or int(self.tdi_stages) != self.tdi_stages or self.tdi_stages < 1:
            raise ValueError(f"tdi_stages must be an integer >= 1 (rows integrated per line), got {self.tdi_stages!r}")
        object.__setattr__(self, "tdi_stages", int(self.tdi_stages))
        for name, unit, zero in (("gain_adu_per_kev", "ADU/keV", False), ("offset_adu", "ADU", True),
                                 ("read_noise_adu", "ADU", True), ("full_scale_adu", "ADU", False)):
            object.__setattr__(self, name, _pos(getattr(self, name), name, unit, allow_zero=zero))

    def absorption(self, energies_kev) -> np.ndarray:
        """Fraction of incident photons absorbed in the screen, ``1 - exp(-mu(E) rho_f d)``, per energy."""
        mu = linear_attenuation(self.scintillator, energies_kev) * self.fill_density
        return 1.0 - np.exp(-mu * self.thickness_mm)

    def signal(self, absorbed_mean, energies_kev, rng=None, noise: bool = True) -> np.ndarray:
        """ADU of pixels given their mean absorbed photons per energy bin.

        Parameters
        ----------
        absorbed_mean : ndarray, shape S + (K,)
            Mean absorbed photons per bin (all TDI stages together).
        energies_kev : ndarray, shape (K,)
        rng : numpy.random.Generator, optional
        noise : bool
            False: the noise-free mean.

        Returns
        -------
        ndarray, shape S
            ``offset + gain sum_k E_k n_k + N(0, read^2 tdi)``, clipped to [0, full_scale].
        """
        lam = np.asarray(absorbed_mean, np.float64)
        e = np.asarray(energies_kev, np.float64)
        if lam.shape[-1:] != e.shape:
            raise ValueError(f"absorbed_mean must end with one axis per energy bin ({e.size}), got {lam.shape}")
        if not noise:
            s = lam @ e
            out = self.offset_adu + self.gain_adu_per_kev * s
        else:
            rng = np.random.default_rng() if rng is None else rng
            s = rng.poisson(lam).astype(np.float64) @ e
            out = self.offset_adu + self.gain_adu_per_kev * s + rng.normal(
                0.0, self.read_noise_adu * math.sqrt(self.tdi_stages), s.shape)
        return np.clip(out, 0.0, self.full_scale_adu)


@dataclass(frozen=True)
class RigPhysics:
    """The X-ray physics of a line: tube, geometry, timing and detector.

    Defaults are typical of commercial food X-ray lines (sources in ``docs/physics.md``): a tungsten
    tube at 80 kV and 6 mA behind 1 mm Be and 1 mm Al, 600 mm source-detector distance, a 0.4 mm GOS line
    detector at 0.952 ms per line (0.4 mm lines at 0.42 m/s).

    Attributes
    ----------
    spectrum : TubeSpectrum
    tube_current_ma : float
    line_time_ms : float
        Integration time of one line (one TDI stage), ms.
    source_detector_mm : float
        Focal spot to detector distance, mm.
    detector : DetectorModel
    """

    spectrum: TubeSpectrum = field(default_factory=TubeSpectrum)
    tube_current_ma: float = 6.0
    line_time_ms: float = 0.952
    source_detector_mm: float = 600.0
    detector: DetectorModel = field(default_factory=DetectorModel)

    def __post_init__(self) -> None:
        if not isinstance(self.spectrum, TubeSpectrum):
            raise TypeError(f"spectrum must be a TubeSpectrum, got {type(self.spectrum).__name__}")
        if not isinstance(self.detector, DetectorModel):
            raise TypeError(f"detector must be a DetectorModel, got {type(self.detector).__name__}")
        object.__setattr__(self, "tube_current_ma", _pos(self.tube_current_ma, "tube_current_ma", "mA"))
        object.__setattr__(self, "line_time_ms", _pos(self.line_time_ms, "line_time_ms", "ms"))
        object.__setattr__(self, "source_detector_mm", _pos(self.source_detector_mm, "source_detector_mm", "mm"))

    def incident_photons(self) -> np.ndarray:
        """Mean photons per energy bin reaching one pixel in one line (all TDI stages), no object, shape (K,)."""
        d = self.detector
        mas = self.tube_current_ma * self.line_time_ms * 1e-3 * d.tdi_stages
        return self.spectrum.fluence(mas, self.source_detector_mm) * d.pixel_mm ** 2

    def absorbed_photons(self, lengths=None) -> np.ndarray:
        """Mean absorbed photons per bin per pixel and line, through ``lengths`` (mapping material -> mm)."""
        e = self.spectrum.energies_kev
        n = self.incident_photons() * self.detector.absorption(e)
        if not lengths:
            return n
        return transmitted_spectrum(lengths, (e, n))* float(n.sum())

    def render(self, lengths, rng=None, noise: bool = True) -> np.ndarray:
        """Detector ADU of every ray through ``lengths`` (mapping material -> path length mm, arrays)."""
        return self.detector.signal(self.absorbed_photons(lengths), self.spectrum.energies_kev, rng, noise)

    def flat_adu(self) -> float:
        """Noise-free ADU of an empty beam (for flat fielding)."""
        return float(self.detector.signal(self.absorbed_photons(), self.spectrum.energies_kev, noise=False))


def photons_per_pixel_line(rig: RigPhysics | None = None) -> dict:
    """The photon budget of a rig per pixel and line (no object in the beam).

    Parameters
    ----------
    rig : RigPhysics, optional
        Default ``RigPhysics()``.

    Returns
    -------
    dict
        ``incident`` (photons reaching a pixel), ``absorbed`` (absorbed in the screen: the Poisson count
        that sets the noise), ``absorption_fraction``, ``mean_absorbed_kev``, ``tube_current_ma``,
        ``line_time_ms``, ``tdi_stages``, ``source_detector_mm``, ``pixel_mm``, ``kvp``, and
        ``equivalent_quanta``: ``(sum E n)^2 / sum E^2 n``, the Poisson count with the same relative noise
        as the energy-integrated signal (lower than ``absorbed`` because energies differ: Swank 1973).
    """
    rig = RigPhysics() if rig is None else rig
    if not isinstance(rig, RigPhysics):
        raise TypeError(f"rig must be a RigPhysics, got {type(rig).__name__}")
    e = rig.spectrum.energies_kev
    inc = rig.incident_photons()
    ab = rig.absorbed_photons()
    return {"incident": float(inc.sum()), "absorbed": float(ab.sum()),
            "absorption_fraction": float(ab.sum() / inc.sum()),
            "mean_absorbed_kev": float(np.sum(ab * e) / ab.sum()),
            "equivalent_quanta": float(np.sum(ab * e) ** 2 / np.sum(ab * e * e)),
            "tube_current_ma": rig.tube_current_ma, "line_time_ms": rig.line_time_ms,
            "tdi_stages": rig.detector.tdi_stages, "source_detector_mm": rig.source_detector_mm,
            "pixel_mm": rig.detector.pixel_mm, "kvp": rig.spectrum.kvp}
