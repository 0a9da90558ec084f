"""Thresholds of the detector: false-alarm rate on noise fields, the rotation-space EC of the oriented bank,
and the noise of the compensated image."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.xray.detection import detect_contaminants, euler_threshold, orientation_roughness
from foodvision.xray.pipeline import InspectorConfig


def _ellipse(shape):
    t, u = np.mgrid[:shape[0], :shape[1]]
    return ((t - shape[0] / 2) / (0.45 * shape[0])) ** 2 + ((u - shape[1] / 2) / (0.45 * shape[1])) ** 2 < 1


@pytest.mark.parametrize("sa,sb", [(3.0, 1.5), (1.6, 0.8), (2.5, 1.0)])
def test_orientation_roughness_matches_the_gaussian_closed_form(sa, sb):
    want = (sa * sa - sb * sb) ** 2 / (4 * sa * sa * sb * sb)
    assert abs(orientation_roughness(sa, sb) / want - 1) < TOL["xray_orientation_roughness_rel"]
    assert orientation_roughness(1.2, 1.2) < 1e-6  # an isotropic kernel does not change with orientation
    with pytest.raises(ValueError, match="across_px"):
        orientation_roughness(1.0, 0.0)
    with pytest.raises(ValueError, match="n_angles"):
        orientation_roughness(1.4, 0.9, n_angles=0)


def test_rotation_threshold_lies_between_one_field_and_the_union_bound():
    n, P, lam = 5e4, 900.0, (0.3, 0.35)
    lth = orientation_roughness(1.4, 0.9)
    t_iso = euler_threshold(1e-2, n, P, [lam])
    t_rot = euler_threshold(1e-2, n, P, [lam], rotations=[(*lam, lth, 6)])
    t_union = euler_threshold(1e-2, n, P, [lam] * 7)
    assert t_iso < t_rot < t_union
    # a sparse bank of very elongated filters: the union bound over its few fields is the smaller term
    t_sparse = euler_threshold(1e-2, n, P, [lam], rotations=[(*lam, 400.0, 2)])
    assert t_sparse == pytest.approx(euler_threshold(1e-2, n, P, [lam] * 3), abs=1e-6)
    # a rotation family alone is allowed, nothing at all is not
    assert euler_threshold(1e-2, n, P, [], rotations=[(*lam, lth, 6)]) > t_iso
    with pytest.raises(ValueError, match="lambdas"):
        euler_threshold(1e-2, n, P, [])
    with pytest.raises(ValueError, match="rotations"):
        euler_threshold(1e-2, n, P, [lam], rotations=[(0.3, 0.3, -1.0, 6)])
    with pytest.raises(ValueError, match="rotations"):
        euler_threshold(1e-2, n, P, [lam], rotations=[(0.3, 0.3)])


@pytest.mark.parametrize("cfg", [{}, {"n_orientations": 6, "along_px": 1.4, "across_px": 0.9}],
                         ids=["isotropic", "rotation-bank"])
def test_false_alarm_rate_on_heteroscedastic_noise_fields(cfg):
    """Observed rate of noise fields whose maximum z exceeds the threshold vs the nominal rate.

    The expected Euler characteristic is that of the continuous field; the maximum over the pixel lattice
    of a field this rough (FWHM ~2.4 px) is lower, so the threshold is conservative (measured ~0.5x the
    nominal rate for the isotropic filter, ~0.4x for the bank, whose orientations are discrete too) --
    never liberal beyond sampling error.
    """
    rng = np.random.default_rng(0)
    shape = (96, 120)
    v = _ellipse(shape)
    sig = 0.5 + 1.5 * np.linspace(0, 1, shape[1])[None, :] * np.ones(shape)
    alpha, n_fields = 0.2, 300
    hits, ts = 0, []
    for _ in range(n_fields):
        r = rng.normal(0, 1, shape) * sig
        _, info = detect_contaminants(r, sig, v, false_alarm_rate=alpha, **cfg)
        hits += info["z_max"] > info["threshold"]
        ts.append(info["threshold"])
    ratio = hits / n_fields / alpha
    assert TOL["xray_false_alarm_ratio_low"] < ratio < TOL["xray_false_alarm_ratio_high"]
    if cfg:  # the bank pays for its extra tests with a higher threshold than one isotropic field
        _, info0 = detect_contaminants(rng.normal(0, 1, shape) * sig, sig, v, false_alarm_rate=alpha)
        assert np.mean(ts) > info0["threshold"]


@settings(max_examples=8, deadline=None)
@given(c=st.floats(1e-2, 1e2), seed=st.integers(0, 2 ** 16))
def test_oriented_bank_is_invariant_to_the_noise_scale(c, seed):
    rng = np.random.default_rng(seed)
    v = _ellipse((48, 60))
    sig = rng.uniform(0.5, 2.0, v.shape)
    r = rng.normal(0, 1, v.shape) * sig
    _, i1 = detect_contaminants(r, sig, v, n_orientations=4)
    _, i2 = detect_contaminants(c * r, c * sig, v, n_orientations=4)
    assert i2["threshold"] == pytest.approx(i1["threshold"], rel=TOL["xray_scale_invariance_rel"])
    assert i2["z_max"] == pytest.approx(i1["z_max"], rel=TOL["xray_scale_invariance_zmax"],
                                        abs=TOL["xray_scale_invariance_zmax"])


def test_bank_parameters_are_validated():
    v = _ellipse((40, 50))
    r = np.zeros(v.shape)
    s = np.ones(v.shape)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="n_orientations"):
            detect_contaminants(r, s, v, n_orientations=bad)
    with pytest.raises(ValueError, match="along_px"):
        detect_contaminants(r, s, v, n_orientations=4, along_px=0.0)
    with pytest.raises(ValueError, match="n_orientations"):
        InspectorConfig(n_orientations=-2)
    with pytest.raises(ValueError, match="across_px"):
        InspectorConfig(across_px=0.0)


def test_compensated_noise_is_white_photon_noise(small_pass, mapper, rig, tmp_path):
    """The residual A - f_XL(D) of a clean fillet: variance = photon noise of the energy-integrated signal, white.

    (This is why neither a smoothed range image nor prewhitening by a noise covariance can raise the
    detector's SNR: the range-noise share and the correlation are a few per cent, docs/inspection.md.)
    """
    from scipy import ndimage as ndi
    from threadpoolctl import threadpool_limits

    from foodvision.xray.pipeline import Inspector
    from foodvision.xray.source import IterSource

    lay, blocks = small_pass
    src = IterSource(iter(blocks), lay.n_ticks)
    insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900,
                     config=InspectorConfig(save_crops="all"), crops_dir=tmp_path)
    with threadpool_limits(1):
        res = list(insp.run(src))
    crop = np.load(tmp_path / res[0].crop)  # the first fillet is clean
    A, D, r = crop["A"].astype(float), crop["D"].astype(float), crop["residual"].astype(float)
    inner = (crop["flag"] == 0) & (D > 5.0) & np.isfinite(A)
    inner = ndi.binary_erosion(inner, iterations=6)
    # photon noise of -ln S for the energy-integrated signal behind the meat: sum w^2 n / (sum w n)^2
    ph = rig.xray.physics()
    lam = ph.absorbed({"meat": D[inner]})
    expected = (lam @ ph.energies ** 2) / (lam @ ph.energies) ** 2
    ratio = np.var(r[inner]) / np.mean(expected)
    assert abs(ratio - 1) < TOL["xray_residual_photon_var_rel"]
    rr = np.where(inner, r - np.mean(r[inner]), 0.0)
    for a, b, m in ((rr[1:], rr[:-1], inner[1:] & inner[:-1]), (rr[:, 1:], rr[:, :-1], inner[:, 1:] & inner[:, :-1])):
        rho = np.sum((a * b)[m]) / m.sum() / np.var(r[inner])
        assert abs(rho) < TOL["xray_residual_lag1_abs"]
