"""The simulated line-scan conveyor: blocks, encoder/time, feeder statistics, faults, valves."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.sim.walnut_line import LineConfig, SimulatedLine


def test_blocks_are_consecutive_uint8_lines():
    line = SimulatedLine(LineConfig(sprite_bank=4), seed=0)
    blocks = list(line.blocks(0.1))
    assert len(blocks) == 4
    for i, b in enumerate(blocks):
        assert b.image.shape == (128, 1500) and b.image.dtype == np.uint8
        assert b.tick0 == 128 * i
    t = [b.t_end_s for b in blocks]
    assert np.all(np.diff(t) > 0)


def test_same_seed_same_belt():
    a = np.concatenate([b.image for b in SimulatedLine(LineConfig(sprite_bank=4), seed=3).blocks(0.05)])
    b = np.concatenate([b.image for b in SimulatedLine(LineConfig(sprite_bank=4), seed=3).blocks(0.05)])
    c = np.concatenate([b.image for b in SimulatedLine(LineConfig(sprite_bank=4), seed=4).blocks(0.05)])
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@settings(max_examples=100, deadline=None)
@given(t=st.floats(0, 3600), var=st.floats(0, 0.2), period=st.floats(0.5, 20))
def test_time_tick_round_trip(t, var, period):
    line = SimulatedLine(LineConfig(speed_variation=var, speed_period_s=period, sprite_bank=1, belt_width_mm=60,
                                    belt_tile_lines=4), seed=0)
    assert abs(line.time_of_tick(line.tick_at_time(t)) - t) < TOL["sorter.time_roundtrip_s"] * max(1, t)


def test_poisson_feeder_rate():
    rate, secs = 200.0, 1.0
    line = SimulatedLine(LineConfig(arrival_rate_hz=rate, sprite_bank=4), seed=11)
    for _ in line.blocks(secs):
        pass
    n = len(line.take_truth())
    expected = rate * line.imaged_ticks / line.config.line_rate_hz
    assert abs(n - expected) < TOL["sorter.poisson_sigmas"] * np.sqrt(expected)


def test_truth_is_on_the_belt_and_composition_follows_config():
    cfg = LineConfig(arrival_rate_hz=300, shell_fraction=0.5, sprite_bank=4, touching_fraction=0.2)
    line = SimulatedLine(cfg, seed=1)
    for _ in line.blocks(1.0):
        pass
    tr = line.take_truth()
    assert all(0 <= t.col0 <= t.col1 < cfg.width_px for t in tr)
    assert all(t.tick0 <= t.centroid[0] <= t.tick1 for t in tr)
    shells = sum(t.label == "shell" for t in tr)
    assert abs(shells - 0.5 * len(tr)) < TOL["sorter.poisson_sigmas"] * np.sqrt(0.25 * len(tr))
    assert any(t.cluster != t.id for t in tr)          # some touching
    assert all(t.mass_g > 0 for t in tr if t.label == "meat")


def test_fragments_are_darker_than_the_belt():
    line = SimulatedLine(LineConfig(sprite_bank=4), seed=2)
    img = np.concatenate([b.image for b in line.blocks(0.2)])
    tr = line.take_truth()
    t = max(tr, key=lambda f: f.area_px)
    r, c = int(round(t.centroid[0])), int(round(t.centroid[1]))
    assert img[r, c] < 0.9 * np.percentile(img, 90)


def test_faults_are_injected():
    line = SimulatedLine(LineConfig(bad_block_rate=0.5, sprite_bank=2, arrival_rate_hz=20), seed=0)
    blocks = list(line.blocks(2.0))
    kinds = {f[2] for f in line.faults}
    assert kinds == {"dropped", "dark", "saturated"}
    assert len(blocks) == 79 - sum(f[2] == "dropped" for f in line.faults)


def test_config_is_validated():
    with pytest.raises(ValueError, match="arrival_rate_hz"):
        LineConfig(arrival_rate_hz=0)
    with pytest.raises(ValueError, match="shell_fraction"):
        LineConfig(shell_fraction=1.5)
    with pytest.raises(ValueError, match="block_lines"):
        LineConfig(block_lines=0)
