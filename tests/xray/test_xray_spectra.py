"""Physics of the line from the field's libraries: spectra, attenuation, polychromatic Beer-Lambert, detector."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foodvision.physics import (
    MATERIALS,
    DetectorModel,
    RigPhysics,
    TubeSpectrum,
    effective_mu,
    linear_attenuation,
    mass_attenuation,
    photons_per_pixel_line,
    transmission,
)
from foodvision.physics.materials import Material, volume_mixture
from tests.tolerances import TOL

# NIST XCOM / SRD 126 (Hubbell & Seltzer), mu/rho with coherent scattering, cm^2/g
NIST = {"water": {40.0: 0.2683, 60.0: 0.2059}, "bone_cortical": {40.0: 0.6655, 60.0: 0.3148}}


@pytest.mark.parametrize("name", sorted(NIST))
def test_mass_attenuation_matches_nist(name):
    for e, ref in NIST[name].items():
        got = float(mass_attenuation(name, e))
        assert got == pytest.approx(ref, rel=TOL["phys.mu_rho_vs_nist_rel"])


def test_materials_table_is_complete_and_normalised():
    for name in ("muscle", "adipose", "skin", "bone_cortical", "bone_partial", "stainless_316", "glass_soda_lime",
                 "granite", "limestone", "pet", "pvc", "pom", "belt_pu", "gos", "csi"):
        m = MATERIALS[name]
        assert math.isclose(sum(m.fractions.values()), 1.0, rel_tol=1e-12)
        assert m.density > 0
    # partly calcified bone lies between muscle and cortical bone at every energy
    e = np.linspace(20, 100, 9)
    mu_p = linear_attenuation("bone_partial", e)
    assert np.all(mu_p > linear_attenuation("muscle", e)) and np.all(mu_p < linear_attenuation("bone_cortical", e))


def test_volume_mixture_is_linear_in_mu():
    a, b = MATERIALS["bone_cortical"], MATERIALS["muscle"]
    m = volume_mixture("mix", {a: 0.3, b: 0.7})
    e = np.array([30.0, 50.0, 80.0])
    expected = 0.3 * linear_attenuation(a, e) + 0.7 * linear_attenuation(b, e)
    np.testing.assert_allclose(linear_attenuation(m, e), expected, rtol=1e-12)


def test_material_errors_name_the_parameter():
    with pytest.raises(ValueError, match="element symbol"):
        Material("x", {"Qq": 1.0}, 1.0)
    with pytest.raises(ValueError, match="density"):
        Material("x", {"H": 1.0}, -1.0)
    with pytest.raises(ValueError, match="material must be"):
        mass_attenuation("unobtainium", 40.0)
    with pytest.raises(ValueError, match="energy_kev"):
        mass_attenuation("water", 0.1)


def test_spectrum_is_spekpys():
    import spekpy

    s = TubeSpectrum(kvp=80.0, anode_angle_deg=20.0, inherent=(("Be", 1.0),), added=(("Al", 1.0),))
    ref = spekpy.Spek(kvp=80.0, th=20.0, dk=1.0, mas=2.0, z=50.0)
    ref.multi_filter([("Be", 1.0), ("Al", 1.0)])
    # photons / mm^2 for 2 mAs at 500 mm: SpekPy's fluence (per cm^2) / 100
    assert s.fluence(2.0, 500.0).sum() == pytest.approx(ref.get_flu() / 100.0, rel=TOL["phys.spekpy_rel"])
    assert s.mean_energy_kev == pytest.approx(ref.get_emean(), rel=1e-6)
    assert s.energies_kev.max() < 80.0 and np.all(s.fluence_per_mas >= 0)
    # more aluminium hardens the beam
    assert TubeSpectrum(added=(("Al", 3.0),)).mean_energy_kev > s.mean_energy_kev
    with pytest.raises(ValueError, match="kvp"):
        TubeSpectrum(kvp=500.0)
    with pytest.raises(ValueError, match="added"):
        TubeSpectrum(added=(("Al", -1.0),))


@settings(max_examples=30, deadline=None)
@given(e=st.floats(20.0, 100.0), lm=st.floats(0.0, 60.0), lb=st.floats(0.0, 10.0), ls=st.floats(0.0, 0.5))
def test_monochromatic_is_beer_lambert(e, lm, lb, ls):
    t = transmission({"muscle": lm, "bone_cortical": lb, "stainless_316": ls}, ([e], [1.0]))
    mu = [float(linear_attenuation(m, e)) for m in ("muscle", "bone_cortical", "stainless_316")]
    assert float(t) == pytest.approx(math.exp(-(mu[0] * lm + mu[1] * lb + mu[2] * ls)), rel=1e-12, abs=1e-300)


def test_polychromatic_per_ray_arrays_and_beam_hardening():
    s = TubeSpectrum()
    eta = DetectorModel().absorption(s.energies_kev)
    t = np.linspace(1.0, 60.0, 25)
    for mat in ("muscle", "bone_cortical", "glass_soda_lime"):
        mu = effective_mu(mat, t, s, eta)
        assert np.all(np.diff(mu) < 0), mat          # effective mu falls with thickness
        e = s.energies_kev
        lin = linear_attenuation(mat, e)
        assert np.all(mu < lin.max()) and np.all(mu > lin.min())
    # a 2-D stack of rays broadcasts
    tr = transmission({"muscle": np.full((3, 4), 20.0), "bone_cortical": np.linspace(0, 3, 4)}, s, eta)
    assert tr.shape == (3, 4) and np.all(np.diff(tr, axis=1) < 0)


def test_photon_count_scales_with_current_time_distance_and_tdi():
    base = RigPhysics()
    n0 = photons_per_pixel_line(base)["absorbed"]
    rel = TOL["phys.exact_rel"]
    assert photons_per_pixel_line(RigPhysics(tube_current_ma=12.0))["absorbed"] == pytest.approx(2 * n0, rel=rel)
    assert photons_per_pixel_line(RigPhysics(line_time_ms=0.952 / 4))["absorbed"] == pytest.approx(n0 / 4, rel=rel)
    assert photons_per_pixel_line(RigPhysics(source_detector_mm=1200.0))["absorbed"] == pytest.approx(n0 / 4, rel=rel)
    assert photons_per_pixel_line(RigPhysics(detector=DetectorModel(tdi_stages=3)))["absorbed"] == pytest.approx(
        3 * n0, rel=rel)
    assert photons_per_pixel_line(RigPhysics(detector=DetectorModel(pixel_mm=0.8)))["absorbed"] == pytest.approx(
        4 * n0, rel=rel)


@settings(max_examples=20, deadline=None)
@given(ma=st.floats(0.5, 20.0), ms=st.floats(0.1, 5.0), d=st.floats(200.0, 2000.0))
def test_photon_count_law(ma, ms, d):
    ref = photons_per_pixel_line(RigPhysics())["incident"]
    got = photons_per_pixel_line(RigPhysics(tube_current_ma=ma, line_time_ms=ms, source_detector_mm=d))["incident"]
    assert got == pytest.approx(ref * (ma / 6.0) * (ms / 0.952) * (600.0 / d) ** 2, rel=TOL["phys.exact_rel"])


def test_default_rig_budget_and_screen():
    d = photons_per_pixel_line()
    assert d["kvp"] == 80.0 and d["pixel_mm"] == 0.4
    assert 0 < d["absorption_fraction"] <= 1 and d["equivalent_quanta"] < d["absorbed"] < d["incident"]
    e = TubeSpectrum().energies_kev
    thin, thick = DetectorModel(thickness_mm=0.2).absorption(e), DetectorModel(thickness_mm=0.8).absorption(e)
    assert np.all(thick >= thin) and np.all((thin > 0) & (thick <= 1)) and thick[-1] < 1


def test_detector_signal_statistics():
    rig = RigPhysics(spectrum=TubeSpectrum(dk_kev=4.0), detector=DetectorModel(read_noise_adu=0.0, offset_adu=0.0))
    lam = rig.absorbed_photons({"muscle": np.full(20000, 20.0)})
    e = rig.spectrum.energies_kev
    adu = rig.detector.signal(lam, e, np.random.default_rng(0))
    g = rig.detector.gain_adu_per_kev
    assert adu.mean() == pytest.approx(g * float(lam[0] @ e), rel=TOL["phys.signal_mean_rel"])
    assert adu.var() == pytest.approx(g * g * float(lam[0] @ (e * e)), rel=TOL["phys.signal_var_rel"])
    with pytest.raises(ValueError, match="tdi_stages"):
        DetectorModel(tdi_stages=0)
    with pytest.raises(ValueError, match="tube_current_ma"):
        RigPhysics(tube_current_ma=-1.0)


def test_twin_hand_set_numbers_against_the_libraries():
    """The twin's tables (sim/materials.py) and photon count (sim/rig.py) vs SpekPy / xraydb (docs/physics.md)."""
    from foodvision.sim import materials as twin
    e = twin.ENERGIES_KEV
    for hand, ours in (("meat", "muscle"), ("bone", "bone_cortical"), ("plastic", "pet")):
        np.testing.assert_allclose(twin.MU_RHO[hand], mass_attenuation(ours, e), rtol=TOL["phys.twin_tissue_rel"])
    np.testing.assert_allclose(twin.MU_RHO["steel"], mass_attenuation("stainless_316", e),
                               rtol=TOL["phys.twin_steel_rel"])
    # glass and stone are SiO2 in the twin: Na, Ca, K and Fe are missing, so they are 10-27 % low at 20-60 keV
    for hand, ours in (("glass", "glass_soda_lime"), ("stone", "granite")):
        ratio = twin.MU_RHO[hand] / mass_attenuation(ours, e)
        assert np.all(ratio[e <= 60] < 0.9) and np.all(ratio > 0.7)
    # the photon count: the hand-set twin's 5000 vs the default rig
    n_twin = 5000.0
    d = photons_per_pixel_line()
    f = TOL["phys.twin_photons_factor"]
    assert n_twin / f < d["equivalent_quanta"] < n_twin * f and n_twin / f < d["absorbed"] < n_twin * f
