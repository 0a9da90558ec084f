"""Statistics of the whitened matched filter and its random-field threshold (the contaminant detector)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage as ndi
from tolerances import TOL

from foodvision.xray.detection import (
    _kernels,
    detect_contaminants,
    estimate_smoothness,
    euler_threshold,
    whitened_filter,
)


def _ellipse(shape=(160, 200)):
    t, u = np.mgrid[:shape[0], :shape[1]]
    return ((t - shape[0] / 2) / (0.45 * shape[0])) ** 2 + ((u - shape[1] / 2) / (0.45 * shape[1])) ** 2 < 1


def test_whitened_filter_is_unit_normal_under_the_null_also_at_the_rim():
    rng = np.random.default_rng(1)
    v = _ellipse()
    sig = 0.5 + 1.5 * np.linspace(0, 1, v.shape[1])[None, :] * np.ones(v.shape)  # photon noise varies 4x
    k = _kernels(1.0, 0, 1.0, 1.0)[0][0]
    rim = v & ~ndi.binary_erosion(v, iterations=3)
    zs_in, zs_rim = [], []
    for _ in range(6):
        r = rng.normal(0, 1, v.shape) * sig
        z = whitened_filter(r, sig, v, k)
        zs_in.append(z[v & ~rim])
        zs_rim.append(z[rim])
    assert abs(np.std(np.concatenate(zs_in)) - 1) < TOL["xray_whitened_null_std_abs"]
    assert abs(np.std(np.concatenate(zs_rim)) - 1) < TOL["xray_whitened_null_std_abs"]
    assert np.all(z[~v] == 0)


@settings(max_examples=15, deadline=None)
@given(c=st.floats(1e-3, 1e3), seed=st.integers(0, 2 ** 16))
def test_whitened_filter_invariant_to_the_noise_scale(c, seed):
    """Scaling residual and sigma together leaves z unchanged (the statistic is a ratio)."""
    rng = np.random.default_rng(seed)
    v = _ellipse((40, 50))
    sig = rng.uniform(0.5, 2.0, v.shape)
    r = rng.normal(0, 1, v.shape) * sig
    k = _kernels(1.0, 0, 1.0, 1.0)[0][0]
    z1 = whitened_filter(r, sig, v, k)
    z2 = whitened_filter(c * r, c * sig, v, k)
    np.testing.assert_allclose(z2, z1, rtol=TOL["xray_scale_invariance_rel"], atol=TOL["xray_scale_invariance_rel"])


@pytest.mark.parametrize("s", [1.0, 1.6])
def test_smoothness_recovers_gaussian_smoothing(s):
    rng = np.random.default_rng(2)
    f = ndi.gaussian_filter(rng.normal(0, 1, (256, 256)), s, mode="wrap")
    f /= f.std()
    lt, lu = estimate_smoothness(f, np.ones(f.shape, bool))
    want = 1.0 / (2.0 * s * s)
    assert abs(lt / want - 1) < TOL["xray_smoothness_rel"]
    assert abs(lu / want - 1) < TOL["xray_smoothness_rel"]
    assert all(math.isnan(x) for x in estimate_smoothness(f[:5, :5], np.ones((5, 5), bool)))


def test_euler_threshold_orders_and_validates():
    lam = [(0.5, 0.5)]
    assert euler_threshold(1e-3, 5e4, 800, lam) > euler_threshold(1e-2, 5e4, 800, lam)
    assert euler_threshold(1e-2, 5e5, 800, lam) > euler_threshold(1e-2, 5e4, 800, lam)
    # two filters (union) need a higher threshold than one
    assert euler_threshold(1e-2, 5e4, 800, lam * 2) > euler_threshold(1e-2, 5e4, 800, lam)
    with pytest.raises(ValueError, match="false_alarm_rate"):
        euler_threshold(0.0, 100, 10, lam)
    with pytest.raises(ValueError, match="lambdas"):
        euler_threshold(0.01, 100, 10, [(0.0, 0.5)])


def test_faint_blob_in_heteroscedastic_noise_found_where_the_noise_is_low():
    """Whitening: a faint blob on the quiet side is detected, the same noise field gives nothing else."""
    rng = np.random.default_rng(4)
    v = _ellipse((120, 160))
    sig = 0.5 + 2.5 * (np.arange(160)[None, :] / 159.0) * np.ones(v.shape)
    r = rng.normal(0, 1, v.shape) * sig
    t, u = np.mgrid[:120, :160]
    r = r + 2.6 * np.exp(-0.5 * ((t - 60) ** 2 + (u - 30) ** 2) / 1.2 ** 2)  # ~5.5 sigma blob on the quiet side
    dets, info = detect_contaminants(r, sig, v, false_alarm_rate=1e-2)
    assert info["roughness"] is not None and info["threshold"] > 3
    assert len(dets) == 1 and abs(dets[0].tick - 60) <= 2 and abs(dets[0].u - 30) <= 2
