"""Materials of the poultry line by elemental composition (mass fractions) and density; their attenuation.

Mass attenuation coefficients come from xraydb (``mu_elam``: the Elam, Ravel and Sieber 2002 tables,
total = photoelectric + coherent + incoherent, cm^2/g), mixed by mass fraction with the mixture rule
``mu/rho = sum_i w_i (mu/rho)_i`` (the rule NIST XCOM applies; Berger et al., doi:10.18434/T48G6X).

Compositions
------------
=================  =====  =========================================================================
name               rho    composition (source)
=================  =====  =========================================================================
muscle             1.05   ICRU Report 44 (1989) skeletal muscle (as tabulated in NIST SRD 126)
adipose            0.95   ICRU Report 44 adipose tissue
skin               1.09   ICRU Report 44 skin
bone_cortical      1.92   ICRU Report 44 cortical bone
bone_partial       1.46   constructed: equal volumes of ICRU-44 cortical bone and muscle (half the
                          mineral of cortical bone: a partly calcified, young-bird bone)
water              1.00   H2O
stainless_316      8.00   AISI 316 nominal (ASTM A240): Cr 17, Ni 12, Mo 2.5, Mn 2, Si 0.75, C 0.08 %,
                          Fe balance
glass_soda_lime    2.40   "Glass, Plate" of the PNNL compendium (McConn et al. 2011, PNNL-15870 Rev. 1)
granite            2.69   oxide analysis of average granite (SiO2 72.0, Al2O3 14.4, K2O 4.1, Na2O 3.7,
                          CaO 1.8, FeO 1.7, Fe2O3 1.2, MgO 0.7 wt %; Le Maitre 1976, doi:10.1093/petrology/17.4.589)
limestone          2.71   calcite CaCO3
pet                1.38   polyethylene terephthalate (C10H8O4)n
pvc                1.38   polyvinyl chloride (C2H3Cl)n
pom                1.41   polyoxymethylene (CH2O)n
belt_pu            1.20   thermoplastic polyether polyurethane belt, PNNL compendium "Polyurethane" (C27H36N2O10)
aluminium          2.699  Al (filters)
gos                7.34   Gd2O2S (terbium doping neglected), full density of a ceramic scintillator
csi                4.51   CsI (thallium doping neglected)
=================  =====  =========================================================================

References
----------
ICRU Report 44, *Tissue Substitutes in Radiation Dosimetry and Measurement* (1989); ICRU Report 46,
*Photon, Electron, Proton and Neutron Interaction Data for Body Tissues* (1992); ICRP Publication 89,
*Basic Anatomical and Physiological Data for Use in Radiological Protection* (2002), doi:10.1016/S0146-6453(03)00002-2.
Hubbell & Seltzer, NIST SRD 126, doi:10.18434/T4D01F.  Elam, Ravel & Sieber (2002), Radiat. Phys. Chem. 63, 121-128.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from foodvision._validation import as_float_array

__all__ = [
    "MATERIALS",
    "Material",
    "from_formula",
    "from_oxides",
    "get_material",
    "linear_attenuation",
    "mass_attenuation",
    "volume_mixture",
]


def _xraydb():
    import xraydb

    return xraydb


@dataclass(frozen=True)
class Material:
    """A material: mass fractions of elements and a density.

    Attributes
    ----------
    name : str
    fractions : mapping str -> float
        Mass fraction per element symbol; normalised to sum 1 on construction (published tables round).
    density : float
        g/cm^3, > 0.
    source : str
        Where the composition comes from.
    """

    name: str
    fractions: Mapping[str, float]
    density: float
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not self.fractions:
            raise ValueError(f"fractions of material {self.name!r} must name at least one element")
        xdb = _xraydb()
        fr = {}
        for el, w in self.fractions.items():
            try:
                xdb.atomic_number(el)
            except (ValueError, KeyError, TypeError):
                raise ValueError(f"fractions of material {self.name!r}: {el!r} is not an element symbol "
                                 "(e.g. 'H', 'Ca', 'Fe')") from None
            w = float(w)
            if not (w >= 0 and math.isfinite(w)):
                raise ValueError(f"fractions of material {self.name!r}: mass fraction of {el} must be >= 0, got {w}")
            fr[el] = w
        total = sum(fr.values())
        if not total > 0:
            raise ValueError(f"fractions of material {self.name!r} must sum to > 0, got {total}")
        object.__setattr__(self, "fractions", {k: v / total for k, v in fr.items()})
        d = float(self.density)
        if not (d > 0 and math.isfinite(d)):
            raise ValueError(f"density of material {self.name!r} must be > 0 g/cm^3, got {self.density!r}")
        object.__setattr__(self, "density", d)


def from_formula(name: str, formula: str, density: float, source: str = "") -> Material:
    """Material from a chemical formula (``"C10H8O4"``): mass fractions from atomic masses (xraydb)."""
    xdb = _xraydb()
    counts = xdb.chemparse(formula)
    mass = {el: n * xdb.atomic_mass(el) for el, n in counts.items()}
    return Material(name, mass, density, source or formula)


def from_oxides(name: str, oxides: Mapping[str, float], density: float, source: str = "") -> Material:
    """Material from an oxide (or any compound) analysis in mass fractions (``{"SiO2": 0.72, ...}``)."""
    xdb = _xraydb()
    fr: dict[str, float] = {}
    for formula, w in oxides.items():
        counts = xdb.chemparse(formula)
        m = {el: n * xdb.atomic_mass(el) for el, n in counts.items()}
        tot = sum(m.values())
        for el, v in m.items():
            fr[el] = fr.get(el, 0.0) + float(w) * v / tot
    return Material(name, fr, density, source)


def volume_mixture(name: str, parts: Mapping[Material, float], source: str = "") -> Material:
    """Mixture of materials by volume fraction (fractions summing to 1): density and mass fractions follow."""
    vf = {m: float(f) for m, f in parts.items()}
    if any(f < 0 for f in vf.values()) or not math.isclose(sum(vf.values()), 1.0, rel_tol=1e-9):
        raise ValueError(f"parts of {name!r} must be volume fractions >= 0 summing to 1, got {list(vf.values())}")
    rho = sum(m.density * f for m, f in vf.items())
    fr: dict[str, float] = {}
    for m, f in vf.items():
        for el, w in m.fractions.items():
            fr[el] = fr.get(el, 0.0) + f * m.density * w / rho
    return Material(name, fr, rho, source)


def __hash_material(self) -> int:
    return hash((self.name, self.density, tuple(sorted(self.fractions.items()))))


Material.__hash__ = __hash_material  # fractions is a dict: hash by value

_ICRU44 = "ICRU Report 44 (1989), as tabulated in NIST SRD 126"
_MUSCLE = Material("muscle", {"H": 0.102, "C": 0.143, "N": 0.034, "O": 0.710, "Na": 0.001, "P": 0.002, "S": 0.003,
                              "Cl": 0.001, "K": 0.004}, 1.05, _ICRU44 + " skeletal muscle")
_CORTICAL = Material("bone_cortical", {"H": 0.034, "C": 0.155, "N": 0.042, "O": 0.435, "Na": 0.001, "Mg": 0.002,
                                       "P": 0.103, "S": 0.003, "Ca": 0.225}, 1.92, _ICRU44 + " cortical bone")

#: The line's materials by name (see the module's table).
MATERIALS: dict[str, Material] = {m.name: m for m in [
    _MUSCLE,
    Material("adipose", {"H": 0.114, "C": 0.598, "N": 0.007, "O": 0.278, "Na": 0.001, "S": 0.001, "Cl": 0.001}, 0.95,
             _ICRU44 + " adipose tissue"),
    Material("skin", {"H": 0.100, "C": 0.204, "N": 0.042, "O": 0.645, "Na": 0.002, "P": 0.001, "S": 0.002,
                      "Cl": 0.003, "K": 0.001}, 1.09, _ICRU44 + " skin"),
    _CORTICAL,
    volume_mixture("bone_partial", {_CORTICAL: 0.5, _MUSCLE: 0.5},
                   "equal volumes of ICRU-44 cortical bone and skeletal muscle (half the mineral)"),
    from_formula("water", "H2O", 1.0),
    Material("stainless_316", {"Fe": 0.6567, "Cr": 0.17, "Ni": 0.12, "Mo": 0.025, "Mn": 0.02, "Si": 0.0075,
                               "C": 0.0008}, 8.00, "AISI 316 nominal composition (ASTM A240)"),
    Material("glass_soda_lime", {"O": 0.459800, "Na": 0.096441, "Si": 0.336553, "Ca": 0.107205}, 2.40,
             "PNNL-15870 Rev. 1 (McConn et al. 2011), Glass, Plate"),
    from_oxides("granite", {"SiO2": 0.720, "Al2O3": 0.144, "K2O": 0.041, "Na2O": 0.037, "CaO": 0.018, "FeO": 0.017,
                            "Fe2O3": 0.012, "MgO": 0.007}, 2.69, "average granite oxide analysis (Le Maitre 1976)"),
    from_formula("limestone", "CaCO3", 2.71, "calcite"),
    from_formula("pet", "C10H8O4", 1.38, "polyethylene terephthalate"),
    from_formula("pvc", "C2H3Cl", 1.38, "polyvinyl chloride"),
    from_formula("pom", "CH2O", 1.41, "polyoxymethylene"),
    from_formula("pmma", "C5H8O2", 1.19, "polymethyl methacrylate (acrylic), PNNL-15870 Rev. 1"),
    from_formula("belt_pu", "C27H36N2O10", 1.20, "PNNL-15870 Rev. 1, Polyurethane"),
    from_formula("aluminium", "Al", 2.699),
    from_formula("gos", "Gd2O2S", 7.34, "gadolinium oxysulfide scintillator"),
    from_formula("csi", "CsI", 4.51, "caesium iodide scintillator"),
]}


def get_material(material) -> Material:
    """A :class:`Material` from itself or its name in :data:`MATERIALS`."""
    if isinstance(material, Material):
        return material
    if isinstance(material, str) and material in MATERIALS:
        return MATERIALS[material]
    raise ValueError(f"material must be a Material or one of {sorted(MATERIALS)}, got {material!r}")


@functools.lru_cache(maxsize=4096)
def _mu_el(el: str, energies: tuple) -> np.ndarray:
    return np.atleast_1d(np.asarray(_xraydb().mu_elam(el, np.asarray(energies) * 1000.0), np.float64))


def mass_attenuation(material, energy_kev) -> np.ndarray:
    """Mass attenuation coefficient mu/rho (cm^2/g, coherent scattering included) at ``energy_kev``.

    Parameters
    ----------
    material : Material or str
        A :class:`Material` or a name of :data:`MATERIALS`.
    energy_kev : float or array_like
        Photon energies, keV, in [1, 800] (the tables' useful range here).

    Returns
    -------
    ndarray
        Same shape as ``energy_kev``: ``sum_i w_i (mu/rho)_i(E)`` from xraydb's ``mu_elam``.

    References
    ----------
    Elam, W. T., Ravel, B. D. & Sieber, J. R. (2002), Radiat. Phys. Chem. 63, 121-128,
    doi:10.1016/S0969-806X(01)00227-4.
    """
    m = get_material(material)
    e = as_float_array(energy_kev, "energy_kev")
    if e.size and (not np.all(np.isfinite(e)) or e.min() < 1.0 or e.max() > 800.0):
        raise ValueError(f"energy_kev must lie in [1, 800] keV, got values in [{e.min()}, {e.max()}]")
    flat = tuple(float(x) for x in e.ravel())
    out = np.zeros(len(flat))
    for el, w in m.fractions.items():
        out += w * _mu_el(el, flat)
    return out.reshape(e.shape)


def linear_attenuation(material, energy_kev) -> np.ndarray:
    """Linear attenuation coefficient mu (1/mm): ``mass_attenuation * density / 10``."""
    m = get_material(material)
    return mass_attenuation(m, energy_kev) * m.density / 10.0
