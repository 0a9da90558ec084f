"""The per-family composition of the non-Gabor kernels gives exactly what the fused kernel gives."""

import itertools

import numpy as np
import pytest

from foodvision.texture import _kernels
from foodvision.texture._fragment import prepare


def _fragments():
    rng = np.random.default_rng(3)
    out = []
    for k in range(12):
        h, w = rng.integers(12, 60, 2)
        img = rng.integers(0, 256, (h, w)).astype(np.uint8)
        yy, xx = np.mgrid[:h, :w]
        mask = ((yy - h / 2) / (h / 2.2)) ** 2 + ((xx - w / 2) / (w / 2.2)) ** 2 < 1
        if k % 3 == 0:
            mask[h // 2, w // 2 - 2:w // 2 + 2] = False        # a hole
        out.append(prepare(img, mask if k % 4 else None))
    return out


@pytest.mark.parametrize("flags", [f for f in itertools.product([False, True], repeat=6)
                                   if sum(f) in (0, 1, 2, 6)])
def test_core_features_by_family_is_the_fused_kernel(flags):
    for f in _fragments():
        a, b = np.full(56, -1.0), np.full(56, -1.0)
        ra = _kernels.core_features(f.image, f.mask, f.use_mask, *flags, a)
        rb = _kernels.core_features_by_family(f.image, f.mask, f.use_mask, *flags, b)
        assert ra == rb
        np.testing.assert_array_equal(a, b)          # same kernels, same arithmetic: bit for bit
        if any(flags):
            assert (a != -1.0).any()                 # something was written
