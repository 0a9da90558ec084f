"""Error statistics (tables 4.1-4.3) and covariance helpers."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from foodvision.camera import error_statistics, flatten_errors
from foodvision.camera.stats import covariance_from_jacobian, find_outliers


def test_known_values():
    e = error_statistics([3.0, 4.0], 0.25)
    assert e["px"] == {"mean": 3.5, "rms": pytest.approx(np.sqrt(12.5)), "std": 0.5, "max": 4.0, "n": 2}
    assert e["mm"]["max"] == 1.0 and e["mm"]["mean"] == pytest.approx(0.875)
    per_point = error_statistics([1.0, 1.0], [0.1, 0.3])
    assert per_point["mm"]["mean"] == pytest.approx(0.2)
    flat = flatten_errors(e)
    assert set(flat) == {"mean_px", "rms_px", "std_px", "max_px", "mean_mm", "rms_mm", "std_mm", "max_mm", "n"}


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, st.integers(1, 50), elements=st.floats(0, 100)))
def test_rms_mean_std_law(d):
    e = error_statistics(d, 1.0)["px"]
    assert e["rms"] ** 2 == pytest.approx(e["mean"] ** 2 + e["std"] ** 2, rel=1e-9, abs=1e-12)
    assert e["mean"] <= e["rms"] + 1e-12 and e["rms"] <= e["max"] + 1e-12


def test_bad_inputs():
    with pytest.raises(ValueError, match="distances_px must be >= 0"):
        error_statistics([-1.0, 2.0])
    with pytest.raises(ValueError, match="distances_px contains"):
        error_statistics([np.nan])
    with pytest.raises(ValueError, match="at least one distance"):
        error_statistics([])
    with pytest.raises(ValueError, match="mm_per_px must be a scalar or have shape"):
        error_statistics([1.0, 2.0], [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="mm_per_px must be finite and > 0"):
        error_statistics([1.0], 0.0)


def test_covariance_of_linear_fit():
    # y = a + b x with known noise: covariance is sigma^2 (X^T X)^-1
    rng = np.random.default_rng(0)
    x = np.linspace(0, 1, 50)
    X = np.column_stack([np.ones_like(x), x])
    r = rng.normal(0, 0.1, 50)
    r -= X @ np.linalg.lstsq(X, r, rcond=None)[0]  # residuals orthogonal to the columns
    cov, s2, cond = covariance_from_jacobian(X, r)
    assert s2 == pytest.approx(r @ r / 48)
    assert np.allclose(cov, s2 * np.linalg.inv(X.T @ X))
    assert cond > 1


def test_covariance_of_an_undetermined_direction_is_huge_not_zero():
    # two identical columns: only their sum is determined, their difference is not
    rng = np.random.default_rng(1)
    x = rng.standard_normal(40)
    J = np.column_stack([x, x, np.ones(40)])
    cov, _, cond = covariance_from_jacobian(J, rng.normal(0, 0.1, 40))
    assert cond > 1e15
    assert np.all(np.diag(cov)[:2] > 1e20) and np.isfinite(cov).all()
    # the determined combination (sum of the first two) keeps a sensible variance
    v = np.array([1.0, 1.0, 0.0])
    assert v @ cov @ v < 1.0


def test_find_outliers():
    d = np.abs(np.random.default_rng(0).normal(0, 1, 200))
    d[17] = 20.0
    idx, sigma = find_outliers(d, 1)
    assert 17 in idx and 0.7 < sigma < 1.3
    assert find_outliers(np.zeros(10), 2)[0] == []
    with pytest.raises(ValueError, match="dims must be 1, 2 or 3"):
        find_outliers(d, 4)
    with pytest.raises(ValueError, match="distances contains"):
        find_outliers(np.array([1.0, np.nan]), 1)
