"""X-ray physics of the poultry line from the field's own libraries.

Tube spectra come from SpekPy (Poludniowski et al. 2021, doi:10.1002/mp.14945), mass attenuation from
xraydb (the Elam, Ravel and Sieber 2002 tables, doi:10.1016/S0969-806X(01)00227-4); materials are given by
elemental composition and density (ICRU Report 44/46, ICRP Publication 89, ...).  Nothing here imports the
simulator: the twin's renderer may call it.

Modules
-------
:mod:`~foodvision.physics.materials`
    Materials by mass fractions and density; mass and linear attenuation.
:mod:`~foodvision.physics.spectrum`
    Tube spectra (kVp, anode angle, filtration, mAs) as photon fluence per energy bin.
:mod:`~foodvision.physics.beam`
    Polychromatic Beer-Lambert through a stack of materials; effective attenuation (beam hardening).
:mod:`~foodvision.physics.detector`
    Scintillator line detector (absorption, energy integration, TDI, dark/read noise, gain) and the rig's
    photon budget per pixel and line.
"""

from foodvision.physics.beam import effective_mu, transmission, transmitted_spectrum
from foodvision.physics.detector import (
           DetectorModel,
           RigPhysics,
           photons_per_pixel_line,
)
from foodvision.physics.materials import (
           MATERIALS,
           Material,
           linear_attenuation,
           mass_attenuation,
)
from foodvision.physics.spectrum import TubeSpectrum

__all__ = [
           "MATERIALS",
           "DetectorModel",
           "Material",
           "RigPhysics",
           "TubeSpectrum",
           "effective_mu",
           "linear_attenuation",
           "mass_attenuation",
           "photons_per_pixel_line",
           "transmission",
           "transmitted_spectrum",
]
