"""Polychromatic Beer-Lambert: a spectrum through a stack of materials, per ray.

For photon fluence ``phi_k`` in energy bin ``k`` and path lengths ``L_m`` (mm) through materials ``m``,
the transmitted fluence is ``phi_k exp(-sum_m mu_m(E_k) L_m)``; an energy-integrating detector of
absorption efficiency ``eta_k`` then sees ``S = sum_k E_k eta_k phi_k exp(...)``.  ``-ln(S / S0)`` grows
less than linearly with thickness because the low energies are removed first (beam hardening): it
follows from the spectrum, with no fitted term.  For a single bin the model is Beer-Lambert exactly.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from foodvision._validation import as_float_array
from foodvision.physics.materials import get_material, linear_attenuation

__all__ = ["effective_mu", "mu_table", "transmission", "transmitted_spectrum"]


def _spectrum_arrays(spectrum):
    if hasattr(spectrum, "energies_kev") and hasattr(spectrum, "weights"):
        return np.asarray(spectrum.energies_kev, float), np.asarray(spectrum.weights, float)
    try:
        e, w = spectrum
        e, w = np.atleast_1d(np.asarray(e, float)), np.atleast_1d(np.asarray(w, float))
    except (TypeError, ValueError):
        raise ValueError("spectrum must be a TubeSpectrum or a pair (energies_kev, weights) of 1-D arrays, "
                         f"got {type(spectrum).__name__}") from None
    if e.ndim != 1 or e.shape != w.shape or e.size == 0 or np.any(w < 0) or not w.sum() > 0:
        raise ValueError(f"spectrum (energies_kev, weights) must be 1-D arrays of one length with weights >= 0 "
                         f"and a positive sum, got shapes {e.shape}, {w.shape}")
    return e, w / w.sum()


def _stack(lengths: Mapping) -> tuple[list, list, tuple]:
    if not isinstance(lengths, Mapping) or not lengths:
        raise ValueError("lengths must be a mapping material -> path length (mm) naming at least one material")
    mats, arrs = [], []
    for m, v in lengths.items():
        mat = get_material(m)
        a = as_float_array(v, f"lengths[{mat.name!r}]")
        if np.any(~np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"lengths[{mat.name!r}] must be finite path lengths >= 0 mm")
        mats.append(mat)
        arrs.append(a)
    return mats, arrs, np.broadcast_shapes(*(a.shape for a in arrs))


def mu_table(materials, energies_kev) -> np.ndarray:
    """Linear attenuation (1/mm) of each material at each energy, shape (M, K)."""
    return np.stack([linear_attenuation(m, energies_kev) for m in materials])


def transmitted_spectrum(lengths: Mapping, spectrum) -> np.ndarray:
    """Transmitted photon fraction per energy bin for every ray.

    Parameters
    ----------
    lengths : mapping (Material or name) -> array_like
        Path length (mm) through each material; arrays broadcast together to the rays' shape ``S``.
    spectrum : TubeSpectrum or (energies_kev, weights)

    Returns
    -------
    ndarray, shape S + (K,)
        ``w_k exp(-sum_m mu_m(E_k) L_m)`` (the incident weights ``w_k`` sum to 1).
    """
    e, w = _spectrum_arrays(spectrum)
    mats, arrs, shape = _stack(lengths)
    mu = mu_table(mats, e)  # (M, K)
    att = np.zeros(shape + (e.size,))
    for i, a in enumerate(arrs):
        att += np.broadcast_to(a, shape)[..., None] * mu[i]
    return w * np.exp(-att)


def transmission(lengths: Mapping, spectrum, efficiency=None, energy_weighted: bool = True) -> np.ndarray:
    """Polychromatic transmitted fraction ``S / S0`` of an energy-integrating (or counting) detector.

    Parameters
    ----------
    lengths : mapping (Material or name) -> array_like
        Path length (mm) per material (see :func:`transmitted_spectrum`).
    spectrum : TubeSpectrum or (energies_kev, weights)
    efficiency : array_like, shape (K,), optional
        Detector absorption per bin (:meth:`~foodvision.physics.detector.DetectorModel.absorption`);
        default 1 (ideal).
    energy_weighted : bool
        True: the signal is the absorbed energy (scintillator line detectors); False: photon counting.

    Returns
    -------
    ndarray, shape S
        ``sum_k v_k w_k exp(-sum_m mu_m(E_k) L_m) / sum_k v_k w_k`` with ``v_k = eta_k E_k`` (or ``eta_k``).
        For one bin this is ``exp(-sum_m mu_m L_m)`` exactly.
    """
    e, w = _spectrum_arrays(spectrum)
    eta = np.ones_like(e) if efficiency is None else np.asarray(efficiency, float)
    if eta.shape != e.shape or np.any(eta < 0):
        raise ValueError(f"efficiency must be >= 0 with one value per energy bin ({e.size}), got shape {eta.shape}")
    v = eta * (e if energy_weighted else 1.0)
    if not np.sum(v * w) > 0:
        raise ValueError("efficiency must be > 0 in some energy bin of the spectrum")
    ts = transmitted_spectrum(lengths, (e, w))
    return ts @ v / float(np.sum(v * w))


def effective_mu(material, thickness_mm, spectrum, efficiency=None) -> np.ndarray:
    """Effective linear attenuation ``-ln(S / S0) / t`` (1/mm) of a slab; it falls with ``t`` (beam hardening)."""
    t = as_float_array(thickness_mm, "thickness_mm")
    if np.any(~(t > 0)):
        raise ValueError("thickness_mm must be > 0 mm")
    return -np.log(transmission({material: t}, spectrum, efficiency)) / t
