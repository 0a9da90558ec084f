"""The twin's X-ray line from the physics library, and the realistic products (folds, overlaps, layers, seams)."""

import dataclasses
import json

import numpy as np
import pytest
from tolerances import TOL

from foodvision.physics import RigPhysics, photons_per_pixel_line, transmission
from foodvision.sim.poultry import (
    KIND_SIZE_RANGES_MM,
    THICKNESS_RANGE_MM,
    FilletLayout,
    make_fillet,
    make_layout,
    make_product,
    render_xray_lines,
)
from foodvision.sim.rig import default_rig
from foodvision.sim.xray_physics import rig_physics


@pytest.fixture(scope="module")
def rig():
    return default_rig()


def test_photons_follow_from_current_line_time_distance_and_pixel(rig):
    xs = rig.xray
    d = xs.photons_per_pixel_line()
    ref = photons_per_pixel_line(RigPhysics(spectrum=rig_physics(xs).spectrum, tube_current_ma=xs.tube_current_ma,
                                            line_time_ms=xs.line_time_ms, source_detector_mm=xs.f * xs.pixel_mm,
                                            detector=rig_physics(xs).detector))
    assert d["absorbed"] == pytest.approx(ref["absorbed"], rel=1e-12)
    assert d["source_detector_mm"] == pytest.approx(760.0)
    assert d["kvp"] == 80.0 and 5.0 <= d["tube_current_ma"] <= 10.0
    # the belt absorbs a few per cent of the open beam
    assert 0.8 * d["absorbed"] < d["absorbed_through_belt"] < d["absorbed"]
    # linear in current, line time and TDI stages, inverse square in distance, proportional to pixel area
    for change, factor in ((dict(tube_current_ma=2 * xs.tube_current_ma), 2.0),
                           (dict(line_time_ms=0.5 * xs.line_time_ms), 0.5), (dict(tdi_stages=3), 3.0),
                           (dict(f=2 * xs.f), 0.25)):
        d2 = dataclasses.replace(xs, **change).photons_per_pixel_line()
        assert d2["absorbed_through_belt"] == pytest.approx(factor * d["absorbed_through_belt"], rel=1e-9), change
    # an explicit photon count (rig files of the hand-set twin) scales the spectrum
    d3 = dataclasses.replace(xs, i0_photons=5000.0).photons_per_pixel_line()
    assert d3["absorbed_through_belt"] == pytest.approx(5000.0)
    with pytest.raises(ValueError, match="photon_noise"):
        dataclasses.replace(xs, photon_noise="laplace").physics()


def test_twin_signal_is_the_polychromatic_energy_integrated_model(rig):
    ph = rig.xray.physics()
    L = np.array([0.0, 2.0, 10.0, 40.0])
    lam = ph.absorbed({"meat": L})
    T = ph.transmission(lam)
    # the library's polychromatic Beer-Lambert with the same spectrum (absorbed photons through the belt)
    ref = transmission({"muscle": L}, (ph.energies, ph.flat))
    np.testing.assert_allclose(T, ref, rtol=1e-12)
    # beam hardening: the effective mu falls with thickness
    mu_eff = -np.log(T[1:]) / L[1:]
    assert np.all(np.diff(mu_eff) < 0)
    # noise: Poisson per energy bin -> mean sum w lam, variance sum w^2 lam (w = E / E_flat)
    rng = np.random.default_rng(0)
    lam1 = np.broadcast_to(ph.absorbed({"meat": np.array([20.0])}), (200, 400, ph.energies.size))
    s = ph.blurred_signal(np.ascontiguousarray(lam1), 0.0, rng)
    w = ph.energies / ph.e_flat
    mean, var = float(lam1[0, 0] @ w), float(lam1[0, 0] @ (w * w))
    assert abs(s.mean() / mean - 1) < TOL["twin_signal_mean_rel"]
    assert abs(s.var() / var - 1) < TOL["twin_signal_var_rel"]
    # the energy weighting makes the signal noisier than a count of the same photons (Swank)
    assert var / mean ** 2 > 1.0 / lam1[0, 0].sum()


def test_products_features_thickness_and_truth(rig):
    rng = np.random.default_rng(5)
    lay = make_layout(rng, 30, belt_x_range=tuple(rig.belt_x_range))
    seen = {k: 0 for k in ("fold", "overlap", "steep_edge", "skin", "fat", "thin")}
    kinds = set()
    for f in lay.fillets:
        assert THICKNESS_RANGE_MM[0] <= f.thickness <= THICKNESS_RANGE_MM[1] + 1e-9
        for k in seen:
            seen[k] += bool(f.features[k])
        assert "on_seam" in f.features
        for c in f.contaminants:
            kinds.add(c.kind)
            if c.kind == "bone_elongated":
                lo, hi = KIND_SIZE_RANGES_MM["bone_elongated"]
                assert lo <= c.size_mm <= hi
                assert 0.15 <= min(c.axes) <= 0.5 + 1e-9  # 0.3-1 mm thick
    assert all(v > 0 for v in seen.values()), seen
    assert {"bone_calcified", "bone_partial", "bone_elongated"} <= kinds
    assert lay.seams
    t = json.loads(json.dumps(lay.truth(rig.xray)))
    assert t["seams"] and all("tick" in s for s in t["seams"])
    f0 = t["fillets"][0]
    for key in ("index", "ticks", "contaminants", "thickness"):  # the first twin's keys are kept
        assert key in f0
    assert set(f0["features"]) >= {"fold", "overlap", "steep_edge", "skin", "fat", "on_seam"}
    # the simple mix is the first twin's layout, draw for draw
    a = make_layout(np.random.default_rng(3), 3, product_mix="simple")
    assert not a.seams and all(not f.features for f in a.fillets)
    assert a.fillets[0].grid.shape == make_fillet(np.random.default_rng(3), 0).grid.shape
    with pytest.raises(ValueError, match="product_mix"):
        make_layout(rng, 1, product_mix="hard")


def _one(f, pitch=0.4):
    f.yaw = 0.0
    _, _, z0, z1 = f.bbox_xz()
    f.center_xz = (0.0, -20.0 - z1)
    _, _, z0, _ = f.bbox_xz()
    return FilletLayout(fillets=[f], pitch_mm=pitch, n_ticks=int((-z0 + 40) / pitch))


def _noise_free_attenuation(lay, rig, k0, k1):
    n = rig.xray.n_pixels
    s = render_xray_lines(lay, rig.xray, k0, k1, np.random.default_rng(0), gain_adu_px=np.ones(n),
                          dark_px=np.zeros(n), noise=False)
    return -np.log(s["adu"] / rig.xray.physics().flat.sum()), s["meat_path"]


def test_fold_gap_fat_and_skin_change_the_attenuation_not_the_surface(rig):
    """A fold's air gap and a fat layer attenuate less than muscle of the surface-to-belt path; skin more."""
    rng = np.random.default_rng(8)
    for _ in range(100):
        f = make_product(rng, 0)
        if f.features["fold"] and f.gap_lo is not None and (f.gap_hi - f.gap_lo).max() > 0.5:
            break
    assert f.features["fold"]
    lay = _one(f)
    k0, k1 = 0, lay.n_ticks
    A, D = _noise_free_attenuation(lay, rig, k0, k1)
    g = dataclasses.replace(f, gap_lo=None, gap_hi=None, fat=None, skin_mm=0.0)
    A0, D0 = _noise_free_attenuation(FilletLayout(fillets=[g], pitch_mm=lay.pitch_mm, n_ticks=lay.n_ticks), rig,
                                     k0, k1)
    np.testing.assert_allclose(D, D0)  # the same surface (what the range line sees)
    on = D > 5
    dA = A[on] - A0[on]
    mu = rig.xray.physics().mu("meat")
    gap_air = float((f.gap_hi - f.gap_lo).max())
    fat = float(f.fat.max()) if f.fat is not None else 0.0
    # the gap (air) and fat lower the attenuation somewhere; muscle-equivalent mm of the change is bounded by them
    assert dA.min() < -0.3 * mu.min() * min(gap_air, 1.0)
    assert dA.min() > -1.5 * mu.max() * (gap_air + fat)


def test_overlap_is_one_product_thicker_where_the_pieces_lie_on_each_other():
    rng = np.random.default_rng(2)
    for _ in range(100):
        f = make_product(rng, 0)
        if f.features["overlap"]:
            break
    assert f.features["overlap"] and f.features["pieces"] == 2
    assert f.features["overlap_mm2"] >= 0
    assert f.grid.max() <= THICKNESS_RANGE_MM[1] + 1e-9


def test_belt_seam_adds_belt_material(rig):
    lay = FilletLayout(fillets=[], pitch_mm=0.4, n_ticks=100,
                       seams=[{"z": -20.0, "length_mm": 12.0, "extra_mm": 1.0}])
    A, _ = _noise_free_attenuation(lay, rig, 0, 100)
    on = A[50, 640], A[20, 640]  # tick 50 = z -20 (on the seam), tick 20 off it
    mu = rig.xray.physics().mu("belt")
    assert 0.7 * mu.min() < on[0] < 1.3 * mu.max()
    assert abs(on[1]) < 1e-9
