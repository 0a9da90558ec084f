"""Hypothesis strategies shared by the texture tests: small images with irregular masks."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from scipy import ndimage as ndi


def make_case(h: int, w: int, seed: int, kind: str, smooth: float) -> tuple[np.ndarray, np.ndarray | None]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(h, w))
    if smooth > 0:
        x = ndi.gaussian_filter(x, smooth)
    x = 128 + 45 * (x - x.mean()) / (x.std() + 1e-12)
    img = np.clip(np.round(x), 0, 255).astype(np.uint8)
    if kind == "none":
        return img, None
    yy, xx = np.mgrid[:h, :w]
    if kind == "ellipse":
        cy, cx = (h - 1) / 2 + rng.uniform(-1, 1), (w - 1) / 2 + rng.uniform(-1, 1)
        ay, ax = max(2.0, h / 2 - rng.uniform(0, 2)), max(2.0, w / 2 - rng.uniform(0, 2))
        mask = ((yy - cy) / ay) ** 2 + ((xx - cx) / ax) ** 2 <= 1
        mask[h // 2 - 1:h // 2 + 2, w // 2 - 1:w // 2 + 2] = True     # at least one interior pixel
    else:  # irregular blob, with a guaranteed 3 x 3 interior block
        blob = ndi.gaussian_filter(rng.normal(size=(h, w)), 2.0)
        mask = blob > np.quantile(blob, 0.4)
        r, c = rng.integers(1, h - 1), rng.integers(1, w - 1)
        mask[r - 1:r + 2, c - 1:c + 2] = True
    return img, mask


cases = st.builds(make_case,
                  h=st.integers(5, 40), w=st.integers(5, 40), seed=st.integers(0, 2**31 - 1),
                  kind=st.sampled_from(["none", "ellipse", "blob"]),
                  smooth=st.sampled_from([0.0, 0.7, 1.5, 3.0]))
