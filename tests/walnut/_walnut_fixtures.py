"""Small shared synthetic data for the walnut tests (cached per process)."""

from __future__ import annotations

import functools

import numpy as np

from foodvision.sim.walnut import GeneratorConfig


def small_config(per_subtype: int = 12, **kw) -> GeneratorConfig:
    counts = {"light_meat": per_subtype, "dark_meat": per_subtype, "shell_inner": per_subtype,
              "shell_outer": per_subtype}
    return GeneratorConfig(counts=counts, **kw)


@functools.cache
def small_dataset(per_subtype: int = 12, seed: int = 5):
    from foodvision.walnut.dataset import synthesize

    return synthesize(seed, small_config(per_subtype))


@functools.cache
def small_features(per_subtype: int = 12, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    ds = small_dataset(per_subtype, seed)
    return ds.features(), ds.y


def blobs(n_per_class: int = 40, n_features: int = 8, informative: int = 2, seed: int = 0):
    """Two Gaussian classes separated along the first ``informative`` features."""
    rng = np.random.default_rng(seed)
    y = np.r_[np.zeros(n_per_class, int), np.ones(n_per_class, int)]
    X = rng.normal(size=(2 * n_per_class, n_features))
    X[:, :informative] += 2.5 * y[:, None]
    return X, y
