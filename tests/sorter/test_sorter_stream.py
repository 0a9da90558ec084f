"""Streaming segmentation: stitching across block boundaries, carry bound, bad data."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.sorter.stream import LineBlock, StreamSegmenter

W = 200
BG = 220


def _belt(seed, n_lines=900, n_blobs=25):
    """A belt image with dark ellipses at random places (many straddle block boundaries)."""
    rng = np.random.default_rng(seed)
    img = np.full((n_lines, W), BG, np.uint8)
    for _ in range(n_blobs):
        c = (int(rng.integers(15, W - 15)), int(rng.integers(20, n_lines - 20)))
        ax = (int(rng.integers(4, 14)), int(rng.integers(4, 18)))
        cv2.ellipse(img, c, ax, float(rng.uniform(0, 180)), 0, 360, int(rng.integers(40, 150)), -1)
    return img


def _reference(img, thr):
    """Components of the whole image at once (the answer a stream must reproduce)."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats((img < thr).astype(np.uint8), connectivity=8)
    out = set()
    for k in range(1, n):
        x, y, w, h, a = stats[k]
        if a >= 12:
            out.add((int(y), int(y + h - 1), int(x), int(x + w - 1), int(a)))
    return out


def _stream(img, block_lines, **kw):
    seg = StreamSegmenter(W, reference_level=BG, threshold=0.9, min_area=12, max_object_lines=300, **kw)
    got = []
    for i, t0 in enumerate(range(0, img.shape[0], block_lines)):
        s, bad = seg.push(LineBlock(t0, img[t0:t0 + block_lines], t_end_s=t0 / 5000.0, index=i))
        assert not bad
        got += s
    got += seg.flush()
    return seg, got


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), block_lines=st.integers(3, 160))
def test_stitching_matches_whole_image_labelling(seed, block_lines):
    img = _belt(seed)
    seg, got = _stream(img, block_lines)
    ref = _reference(img, np.ceil(0.9 * BG))
    keys = [(s.tick0, s.tick1, s.col0, s.col1, s.area) for s in got]
    assert len(keys) == len(set(keys)), "an object was emitted twice"
    assert set(keys) == ref
    # objects that reached the last line come out only at flush, flagged truncated
    for s in got:
        assert ("truncated" in s.flags) == (s.tick1 == img.shape[0] - 1)


def test_masks_and_crops_are_the_object(seed=3):
    img = _belt(seed)
    _, got = _stream(img, 37)
    for s in got:
        r0, c0 = s.crop_tick0, s.crop_col0
        sub = img[r0:r0 + s.mask.shape[0], c0:c0 + s.mask.shape[1]]
        assert s.mask.sum() == s.area
        assert (sub[s.mask] < np.ceil(0.9 * BG)).all()
        # flat-fielded with a uniform backlight at the reference level: the crop is the raw image
        assert np.abs(s.image[s.mask].astype(int) - sub[s.mask].astype(int)).max() <= 1
        assert s.mask.shape == s.image.shape
        # crop margin of background around the bounding box where the stream has it
        assert s.mask[:, 0].sum() == 0 or s.col0 == 0


def test_carry_is_bounded_and_long_objects_are_oversize():
    img = np.full((1200, W), BG, np.uint8)
    img[100:1100, 90:110] = 60            # a 1000-line jam
    seg = StreamSegmenter(W, reference_level=BG, threshold=0.9, max_object_lines=300)
    out, max_carry = [], 0
    for t0 in range(0, 1200, 64):
        s, _ = seg.push(LineBlock(t0, img[t0:t0 + 64], t0 / 5000.0))
        out += s
        max_carry = max(max_carry, seg.carry_lines)
    out += seg.flush()
    assert max_carry <= 300 + 64
    assert out and all("oversize" in s.flags for s in out[:-1])
    assert sum(s.area for s in out) == 1000 * 20


@pytest.mark.parametrize("fault", ["dark", "saturated", "shape", "dtype", "gap"])
def test_bad_blocks_become_bad_regions_and_stream_goes_on(fault):
    img = _belt(1, n_lines=640)
    seg = StreamSegmenter(W, reference_level=BG, threshold=0.9)
    bad_all, segs = [], []
    for i, t0 in enumerate(range(0, 640, 64)):
        blk = img[t0:t0 + 64]
        tick0 = t0
        if i == 5:
            if fault == "dark":
                blk = (blk // 16).astype(np.uint8)
            elif fault == "saturated":
                blk = np.full_like(blk, 255)
            elif fault == "shape":
                blk = blk[:, :-3]
            elif fault == "dtype":
                blk = blk.astype(np.float32)
            elif fault == "gap":
                continue                    # the block never arrives
        s, bad = seg.push(LineBlock(tick0, blk, t0 / 5000.0))
        segs += s
        bad_all += bad
    assert len(bad_all) == 1
    assert (bad_all[0].tick0, bad_all[0].tick1) == (320, 383)
    assert bad_all[0].reason.startswith("tick_gap" if fault == "gap" else "bad_block")
    # objects after the fault are still found
    assert any(s.tick0 > 400 for s in segs)
    # nothing found inside the bad ticks except objects cut by them (truncated)
    for s in segs:
        if s.tick0 <= 383 and s.tick1 >= 320:
            assert "truncated" in s.flags or s.tick1 < 320 or s.tick0 > 383


def test_flat_field_tracks_illumination_drift():
    img = _belt(7, n_lines=1600, n_blobs=40).astype(np.float32)
    gain = np.linspace(1.0, 0.85, img.shape[0])[:, None] * np.linspace(0.97, 1.03, W)[None, :]
    dim = np.clip(img * gain, 0, 255).astype(np.uint8)
    _, ref = _stream(img.astype(np.uint8), 64)
    _, got = _stream(dim, 64)
    assert len(got) == len(ref)
    for a, b in zip(sorted(ref, key=lambda s: (s.tick0, s.col0)), sorted(got, key=lambda s: (s.tick0, s.col0))):
        assert abs(a.area - b.area) <= TOL["sorter.area_rel_drift"] * a.area
        # the crops are flat-fielded back to the reference level
        assert abs(float(a.image[a.mask].mean()) - float(b.image[b.mask].mean())) < 0.05 * BG


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="threshold"):
        StreamSegmenter(W, threshold=1.5)
    with pytest.raises(ValueError, match="width"):
        StreamSegmenter(0)
    with pytest.raises(ValueError, match="max_object_lines"):
        StreamSegmenter(W, max_object_lines=1)
