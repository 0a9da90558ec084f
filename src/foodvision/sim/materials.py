"""X-ray attenuation of meat and foreign bodies, and a polychromatic (beam-hardening) source.

Mass attenuation coefficients mu/rho (cm^2/g, coherent scattering included) are
tabulated at 20-100 keV from the NIST tables of Hubbell and Seltzer, *Tables of
X-Ray Mass Attenuation Coefficients and Mass Energy-Absorption Coefficients*,
NIST Standard Reference Database 126 (NISTIR 5632, 1995/2004),
doi:10.18434/T4D01F, which list the ICRU Report 44 body tissues directly and
elements from which mixtures follow by the mixture rule
mu/rho = sum_i w_i (mu/rho)_i (the rule XCOM applies; Berger et al., XCOM,
doi:10.18434/T48G6X).  Values are rounded to 3-4 significant figures; between
table energies we interpolate log-log, as the tables' own documentation advises.

=================  =======  =====================================================
material           rho      source of mu/rho
=================  =======  =====================================================
meat               1.05     ICRU-44 skeletal muscle (NIST table)
bone               1.92     ICRU-44 cortical bone (NIST table)
bone_partial       1.92     cortical bone; a fragment's calcified volume fraction
                            (0.35-0.75) mixes it with meat (see ``mixture_mu``)
steel              8.00     iron (Z = 26) table; AISI 304/316 are ~70 % Fe and
                            their Cr/Ni bracket Fe, so Fe is within ~5 % at 30-60 keV
glass              2.50     SiO2 by the mixture rule from Si and O (soda-lime glass
                            density; its Na/Ca raise mu a little, so this is mild)
stone              2.65     SiO2 (quartz/granite-like pebble) by the mixture rule
plastic            1.38     PET, C10H8O4 (H 0.042, C 0.625, O 0.333 by mass) by the
                            mixture rule: about 12 % above meat at 40 keV, i.e.
                            "close to meat in attenuation"
aluminium          2.699    element table (source filtration)
=================  =======  =====================================================

Beam hardening.  The tube (default 60 kVp, tungsten anode) emits a Kramers
spectrum N(E) ~ (E_max - E) / E photons per keV (Kramers 1923,
doi:10.1080/14786442308565105), filtered by ``filter_mm`` of aluminium; the
detector integrates energy, so spectral weights are w(E) ~ E N(E) exp(-mu_Al(E) t).
The transmitted fraction through material lengths L_m is
``sum_k w_k exp(-sum_m mu_m(E_k) L_m)``, so -ln(I/I0) grows less than linearly
with thickness (the effective energy rises): plain Beer-Lambert is not exact.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from foodvision._validation import as_float_array, check_positive

__all__ = ["ENERGIES_KEV", "MU_RHO", "DENSITY", "MATERIALS", "mu_linear", "mixture_mu", "Spectrum",
           "transmission", "effective_mu"]

#: Table energies (keV).
ENERGIES_KEV = np.array([20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 100.0])

_H = np.array([0.3695, 0.3570, 0.3458, 0.3355, 0.3260, 0.3091, 0.2944])
_C = np.array([0.4418, 0.2562, 0.2076, 0.1871, 0.1753, 0.1610, 0.1514])
_O = np.array([0.8651, 0.3779, 0.2585, 0.2132, 0.1907, 0.1678, 0.1551])
_SI = np.array([4.464, 1.436, 0.7012, 0.4385, 0.3207, 0.2228, 0.1835])

#: Mass attenuation coefficients mu/rho in cm^2/g at ``ENERGIES_KEV``.
MU_RHO: dict[str, np.ndarray] = {
    "meat": np.array([0.8205, 0.3783, 0.2685, 0.2262, 0.2048, 0.1823, 0.1693]),
    "bone": np.array([4.001, 1.331, 0.6655, 0.4242, 0.3148, 0.2229, 0.1855]),
    "steel": np.array([25.68, 8.176, 3.629, 1.958, 1.205, 0.5952, 0.3717]),
    "glass": 0.4674 * _SI + 0.5326 * _O,
    "stone": 0.4674 * _SI + 0.5326 * _O,
    "plastic": 0.042 * _H + 0.625 * _C + 0.333 * _O,
    "aluminium": np.array([3.441, 1.128, 0.5685, 0.3681, 0.2778, 0.2018, 0.1704]),
}
MU_RHO["bone_partial"] = MU_RHO["bone"]

#: Densities in g/cm^3.
DENSITY: dict[str, float] = {"meat": 1.05, "bone": 1.92, "bone_partial": 1.92, "steel": 8.00, "glass": 2.50,
                             "stone": 2.65, "plastic": 1.38, "aluminium": 2.699}

#: Material names known to :func:`mu_linear`.
MATERIALS = tuple(MU_RHO)


def mu_linear(material: str, energy_kev) -> np.ndarray:
    """Linear attenuation coefficient of a material in 1/mm.

    Parameters
    ----------
    material : str
        One of :data:`MATERIALS`.
    energy_kev : float or array_like
        Photon energies in keV, within 20-100 keV.

    Returns
    -------
    ndarray
        mu in 1/mm, same shape as ``energy_kev`` (log-log interpolation of the
        NIST table, times density, divided by 10 for cm -> mm).

    References
    ----------
    Hubbell & Seltzer, NIST SRD 126, doi:10.18434/T4D01F.
    """
    if material not in MU_RHO:
        raise ValueError(f"material must be one of {MATERIALS}, got {material!r}")
    e = as_float_array(energy_kev, "energy_kev")
    if np.any(e < ENERGIES_KEV[0]) or np.any(e > ENERGIES_KEV[-1]):
        raise ValueError(f"energy_kev must lie in [{ENERGIES_KEV[0]}, {ENERGIES_KEV[-1]}] keV (the table's range), "
                         f"got values in [{e.min()}, {e.max()}]")
    mr = np.exp(np.interp(np.log(e), np.log(ENERGIES_KEV), np.log(MU_RHO[material])))
    return mr * DENSITY[material] / 10.0


def mixture_mu(fraction_a: float, material_a: str, material_b: str, energy_kev) -> np.ndarray:
    """Linear attenuation (1/mm) of a volume mixture: ``f mu_a + (1 - f) mu_b``.

    Used for partly calcified bone: cortical bone with volume fraction ``f`` in meat.
    """
    f = float(fraction_a)
    if not 0.0 <= f <= 1.0:
        raise ValueError(f"fraction_a must be in [0, 1], got {fraction_a!r}")
    return f * mu_linear(material_a, energy_kev) + (1.0 - f) * mu_linear(material_b, energy_kev)


@dataclass(frozen=True)
class Spectrum:
    """Discretised energy-weighted tube spectrum after filtration.

    Parameters
    ----------
    kvp : float
        Tube voltage (kV); the spectrum ends at ``kvp`` keV (<= 100).
    filter_mm : float
        Aluminium filtration (mm).
    n_bins : int
        Number of energy bins between 20 keV and ``kvp``.
    """

    kvp: float = 60.0
    filter_mm: float = 1.5
    n_bins: int = 8

    def __post_init__(self) -> None:
        check_positive(self.kvp, "kvp")
        if not 25.0 <= self.kvp <= 100.0:
            raise ValueError(f"kvp must be in [25, 100] kV (the attenuation table's range), got {self.kvp}")
        check_positive(self.filter_mm, "filter_mm", strict=False)
        if int(self.n_bins) < 1:
            raise ValueError(f"n_bins must be >= 1, got {self.n_bins}")

    @property
    def energies(self) -> np.ndarray:
        """Bin centre energies (keV), shape (n_bins,)."""
        edges = np.linspace(20.0, self.kvp, int(self.n_bins) + 1)
        return 0.5 * (edges[1:] + edges[:-1])

    @property
    def weights(self) -> np.ndarray:
        """Normalised energy weights of the detected signal, shape (n_bins,), summing to 1."""
        e = self.energies
        w = e * (self.kvp - e) / e * np.exp(-mu_linear("aluminium", e) * self.filter_mm)
        return w / w.sum()

    @property
    def effective_energy(self) -> float:
        """Weighted mean energy of the unattenuated beam (keV)."""
        return float(np.sum(self.weights * self.energies))

    def mu_table(self, materials: tuple[str, ...] = MATERIALS) -> np.ndarray:
        """mu (1/mm) of each material at each bin, shape (len(materials), n_bins)."""
        return np.stack([mu_linear(m, self.energies) for m in materials])


def transmission(lengths: Mapping[str, np.ndarray], spectrum: Spectrum | None = None) -> np.ndarray:
    """Polychromatic transmitted fraction I/I0 through material path lengths.

    Parameters
    ----------
    lengths : mapping str -> array_like
        Path length (mm) through each material; arrays broadcast together.
        Keys from :data:`MATERIALS`; a key ``"bone_partial"`` is full cortical
        bone, so pass its calcified length (fraction times chord) and the rest as meat.
    spectrum : Spectrum, optional
        Defaults to ``Spectrum()`` (60 kVp, 1.5 mm Al).

    Returns
    -------
    ndarray
        I/I0 in (0, 1].
    """
    spectrum = spectrum or Spectrum()
    if not lengths:
        raise ValueError("lengths must name at least one material")
    arrays = {}
    for m, v in lengths.items():
        if m not in MU_RHO:
            raise ValueError(f"lengths has unknown material {m!r}; expected keys from {MATERIALS}")
        a = as_float_array(v, f"lengths[{m!r}]")
        if np.any(a < 0):
            raise ValueError(f"lengths[{m!r}] must be >= 0 mm")
        arrays[m] = a
    shape = np.broadcast_shapes(*(a.shape for a in arrays.values()))
    out = np.zeros(shape)
    e = spectrum.energies
    for wk, ek in zip(spectrum.weights, e):
        att = np.zeros(shape)
        for m, a in arrays.items():
            att = att + float(mu_linear(m, ek)) * a
        out += wk * np.exp(-att)
    return out


def effective_mu(material: str, thickness_mm, spectrum: Spectrum | None = None) -> np.ndarray:
    """Effective attenuation -ln(I/I0)/t (1/mm) of a slab: falls with t (beam hardening)."""
    t = as_float_array(thickness_mm, "thickness_mm")
    if np.any(t <= 0):
        raise ValueError("thickness_mm must be > 0")
    return -np.log(transmission({material: t}, spectrum)) / t
