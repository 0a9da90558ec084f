"""Wavelet band energies (section 5.3.3): 3-level 2-D Haar DWT, averaged over the grid placements.

Definitions (docs/spec-notes.md "Texture features" and docs/texture.md):

* **Wavelet: Haar** (orthonormal), 3 levels, band energies
  ``wavelet_L3 = E_LL3 / E_total`` and ``wavelet_Hk = (E_HLk + E_LHk + E_HHk) / E_total``.
  With an orthogonal wavelet and a periodic ("periodization") boundary the DWT
  is an orthogonal transform: the energy of a channel's reconstruction equals
  that of its coefficients (eq. 5.12 needs no reconstruction) and the four
  energies add up to the image energy.  Haar has the shortest support (2
  taps), which matters for fragments of 25 px (level 3 works on 8 x 8 blocks;
  a longer filter would mostly see background), and its combined detail
  energy HL + LH + HH of a 2 x 2 block is unchanged by 90-degree rotations and
  flips of the block.
* **Grid placement**: a decimated DWT's band energies depend on where the
  dyadic grid falls on the fragment; for 24-80 px fragments a 90-degree
  rotation or flip changed them by 20-100 % (docs/texture.md), which defeats a
  rotation-invariant feature.  We therefore use the *mean over all 64
  placements* of the level-3 grid of the decimated DWT's band energies.  This
  equals the energies of the undecimated (stationary) Haar transform divided by
  4^j at level j (Nason and Silverman 1995), keeps the four values summing to
  1, is exactly invariant to translations, 90-degree rotations and flips, and
  costs one pass per level.
* **Boundary/background**: as for the Gabor family, the foreground mean is
  subtracted and the background (and everything outside the image) is 0; the
  boundary mode is therefore zero padding (equivalently periodization on a
  grid padded with >= 7 zeros).  The energies describe how the fragment's
  grey-level *variance* splits over the scales (its brightness, which would
  otherwise dominate E_L3, is measured by the histogram family).  A constant
  fragment (E_total = 0) gives 0 for all four.

References: S. G. Mallat, "A theory for multiresolution signal decomposition:
the wavelet representation", IEEE TPAMI 11(7), 674-693, 1989,
doi:10.1109/34.192463; G. P. Nason, B. W. Silverman, "The stationary wavelet
transform and some statistical applications", in Wavelets and Statistics,
Lecture Notes in Statistics 103, Springer, 1995.
"""

from __future__ import annotations

import numpy as np

from foodvision.texture import _kernels
from foodvision.texture._fragment import Fragment, prepare

__all__ = ["wavelet_features", "WAVELET", "MODE", "LEVELS"]

#: The PyWavelets names of the choices above (for comparison with pywt.wavedec2 / pywt.swt2).
WAVELET = "haar"
MODE = "periodization"
LEVELS = 3


def _values(frag: Fragment, plan: bool = True) -> np.ndarray:
    """The 4 values; the kernel :func:`extract` runs (``_kernels.haar_band_energies``)."""
    return frag.core_slice(_kernels.O_WAVELET, 4, wavelet=True)


def wavelet_features(image, mask=None) -> np.ndarray:
    """The 4 wavelet features P_L3, P_H1, P_H2, P_H3 (normalised band energies, eq. 5.13).

    Parameters
    ----------
    image : (H, W) uint8 ndarray
    mask : (H, W) bool ndarray, optional

    Returns
    -------
    features : (4,) float64 ndarray
        Fractions of the total energy; they sum to 1 (or are all 0 for a
        constant fragment).

    Notes
    -----
    Haar wavelet, 3 levels, energies averaged over the 64 placements of the
    dyadic grid, background at the foreground mean (see the module
    docstring).  Mallat 1989, doi:10.1109/34.192463; Nason and Silverman 1995
    (the stationary wavelet transform).
    """
    return _values(prepare(image, mask))
