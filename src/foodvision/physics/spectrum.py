"""X-ray tube spectra from SpekPy: photon fluence per energy bin per mAs at a distance.

SpekPy computes the bremsstrahlung and characteristic emission of a tube from its kVp, anode angle and
target, and attenuates it by filters from its own material data (all shipped with the package: no
download at run time).  Its fluence is in photons / (cm^2 keV mAs) at ``z`` cm from the focal spot.

References
----------
Poludniowski, G., Omar, A., Bujila, R. & Andreo, P. (2021), "Technical Note: SpekPy v2.0 - a software
toolkit for modeling x-ray tube spectra", Med. Phys. 48, 3630-3637, doi:10.1002/mp.14945.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["TubeSpectrum"]


def _check(value, name, lo, hi, unit, strict_lo=True) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    ok = math.isfinite(v) and (v > lo if strict_lo else v >= lo) and v <= hi
    if not ok:
        raise ValueError(f"{name} must be in {'(' if strict_lo else '['}{lo}, {hi}] {unit}, got {value!r}")
    return v


@functools.lru_cache(maxsize=64)
def _spekpy(kvp, th, targ, filters, dk):
    import spekpy

    s = spekpy.Spek(kvp=kvp, th=th, targ=targ, dk=dk, mas=1.0, z=100.0)
    if filters:
        s.multi_filter(list(filters))
    k, f = s.get_spectrum(diff=False)  # photons / cm^2 / mAs per bin at 100 cm
    k, f = np.asarray(k, np.float64), np.asarray(f, np.float64)
    keep = (f > 0) & (k >= 1.0)
    return k[keep], f[keep]


@dataclass(frozen=True)
class TubeSpectrum:
    """A filtered tube spectrum: bin energies and photon fluence per mAs at 1 m.

    Attributes
    ----------
    kvp : float
        Tube voltage, kV, in (10, 150].
    anode_angle_deg : float
        Anode (target) angle, degrees, in (0, 45].
    target : str
        Anode material for SpekPy: ``"W"`` (tungsten), ``"Mo"`` or ``"Rh"``.
    inherent : tuple of (str, float)
        Inherent filtration as (SpekPy material name, thickness mm), e.g. the beryllium window.
    added : tuple of (str, float)
        Added filtration, e.g. ``(("Al", 1.0),)``.
    dk_kev : float
        Width of the energy bins, keV (0.5-10).

    Examples
    --------
    >>> from foodvision.physics.spectrum import TubeSpectrum
    >>> s = TubeSpectrum(kvp=80.0)
    >>> float(s.energies_kev.max())          # centre of the last 1 keV bin, which ends at the kVp
    79.5
    """

    kvp: float = 80.0
    anode_angle_deg: float = 20.0
    target: str = "W"
    inherent: tuple = (("Be", 1.0),)
    added: tuple = (("Al", 1.0),)
    dk_kev: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "kvp", _check(self.kvp, "kvp", 10.0, 150.0, "kV"))
        object.__setattr__(self, "anode_angle_deg", _check(self.anode_angle_deg, "anode_angle_deg", 0.0, 45.0,
                                                           "degrees"))
        object.__setattr__(self, "dk_kev", _check(self.dk_kev, "dk_kev", 0.5, 10.0, "keV", strict_lo=False))
        if self.target not in ("W", "Mo", "Rh"):
            raise ValueError(f"target must be 'W', 'Mo' or 'Rh' (anode materials of SpekPy), got {self.target!r}")
        for name in ("inherent", "added"):
            try:
                filt = tuple((str(m), float(t)) for m, t in getattr(self, name))
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a sequence of (material, thickness_mm) pairs, "
                                 f"got {getattr(self, name)!r}") from None
            if any(not (t >= 0 and math.isfinite(t)) for _, t in filt):
                raise ValueError(f"{name} thicknesses must be >= 0 mm, got {filt}")
            object.__setattr__(self, name, filt)

    def _raw(self):
        return _spekpy(self.kvp, self.anode_angle_deg, self.target, tuple(self.inherent) + tuple(self.added),
                       self.dk_kev)

    @property
    def energies_kev(self) -> np.ndarray:
        """Bin centre energies (keV), shape (K,)."""
        return self._raw()[0].copy()

    @property
    def fluence_per_mas(self) -> np.ndarray:
        """Photons / cm^2 / mAs in each bin at 1 m from the focal spot, shape (K,)."""
        return self._raw()[1].copy()

    def fluence(self, mas: float = 1.0, distance_mm: float = 1000.0) -> np.ndarray:
        """Photons / mm^2 in each bin for ``mas`` at ``distance_mm`` (inverse square from SpekPy's 1 m)."""
        mas = _check(mas, "mas", 0.0, 1e9, "mAs", strict_lo=False)
        d = _check(distance_mm, "distance_mm", 0.0, 1e6, "mm")
        return self.fluence_per_mas * mas * (1000.0 / d) ** 2 / 100.0

    @property
    def weights(self) -> np.ndarray:
        """Photon fraction per bin (sums to 1), shape (K,)."""
        f = self.fluence_per_mas
        return f / f.sum()

    @property
    def mean_energy_kev(self) -> float:
        """Fluence-weighted mean energy (keV)."""
        return float(np.sum(self.weights * self.energies_kev))
