"""Segmentation of backlit fragments (Otsu + morphology + hole filling)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.sim.walnut import SUBTYPES, expose, fragment_transmittance, render_fragment
from foodvision.walnut.segmentation import foreground_threshold, segment_fragments, segment_largest


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), sub=st.sampled_from(SUBTYPES), size=st.floats(5.0, 25.0))
def test_recovers_the_true_footprint(seed, sub, size):
    img, mask = render_fragment(np.random.default_rng(seed), sub, size_mm=size)
    seg = segment_largest(img)
    iou = (seg & mask).sum() / (seg | mask).sum()
    assert iou >= TOL["walnut.segment_iou_min"]


def test_all_fragments_found_largest_first():
    rng = np.random.default_rng(4)
    belt = np.ones((200, 300), np.float32)
    truth = np.zeros(belt.shape, bool)
    for (r, c), sub, size in (((10, 10), "light_meat", 20.0), ((20, 170), "shell_outer", 12.0),
                              ((120, 120), "dark_meat", 8.0)):
        app, m = fragment_transmittance(rng, sub, size_mm=size, canvas=int(min(120, 200 - r, 300 - c)))
        h, w = app.shape
        belt[r:r + h, c:c + w] = np.minimum(belt[r:r + h, c:c + w], app)
        truth[r:r + h, c:c + w] |= m
    img = expose(belt, rng)
    lab, n = segment_fragments(img)
    assert n == 3
    areas = [int((lab == k).sum()) for k in (1, 2, 3)]
    assert areas == sorted(areas, reverse=True)
    assert np.array_equal(segment_largest(img), lab == 1)
    assert ((lab > 0) & truth).sum() / ((lab > 0) | truth).sum() > TOL["walnut.segment_iou_min"]


def test_holes_are_filled():
    app = np.ones((80, 80), np.float32)
    yy, xx = np.mgrid[:80, :80]
    ring = (np.hypot(yy - 40, xx - 40) < 25)
    app[ring] = 0.2
    app[np.hypot(yy - 40, xx - 40) < 5] = 1.0   # a bright translucent spot inside
    img = expose(app, np.random.default_rng(0))
    seg = segment_largest(img)
    assert seg[40, 40]


def test_bare_film_has_no_fragment():
    img = expose(np.ones((64, 64), np.float32), np.random.default_rng(0))
    lab, n = segment_fragments(img)
    assert n == 0
    with pytest.raises(ValueError, match="no fragment"):
        segment_largest(img)


def test_threshold_is_capped_below_the_film():
    img = expose(np.ones((64, 64), np.float32), np.random.default_rng(0))
    assert foreground_threshold(img) <= 0.9 * np.percentile(img, 95) + 1e-9


def test_bad_input():
    with pytest.raises(ValueError, match="image"):
        segment_fragments(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises((TypeError, ValueError), match="image"):
        segment_fragments(np.zeros((8, 8), np.float64))
    with pytest.raises(ValueError, match="min_area_px"):
        segment_fragments(np.zeros((8, 8), np.uint8), min_area_px=0)
    with pytest.raises(ValueError, match="max_rel"):
        segment_fragments(np.zeros((8, 8), np.uint8), max_rel=1.5)
