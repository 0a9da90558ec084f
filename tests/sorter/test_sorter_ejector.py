"""Nozzle bank geometry, encoder-timed scheduling, and timing against the simulated belt."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.sim.walnut_line import LineConfig, SimulatedLine
from foodvision.sorter.ejector import EjectorScheduler, FireCommand, NozzleBank, TickClock


@settings(max_examples=200, deadline=None)
@given(c0=st.floats(0, 1499), w=st.floats(0, 300), n=st.integers(8, 200), m=st.integers(0, 10))
def test_nozzles_cover_the_object(c0, w, n, m):
    bank = NozzleBank(width_px=1500, n_nozzles=n, col_margin_px=m)
    c1 = min(c0 + w, 1499.0)
    n0, n1 = bank.nozzles_for(c0, c1)
    lo, hi = bank.nozzle_span(n0)[0], bank.nozzle_span(n1)[1]
    assert lo <= max(c0 - m, 0) + 1e-9 and hi >= min(c1 + m, 1499) - 1e-9
    # and no more nozzles than needed
    if n1 > n0:
        assert bank.nozzle_span(n0)[1] > max(c0 - m, 0) - 1e-9
        assert bank.nozzle_span(n1)[0] <= min(c1 + m, 1499) + 1e-9


@settings(max_examples=100, deadline=None)
@given(t0=st.integers(0, 10**7), length=st.integers(0, 400), rate=st.floats(1000, 20000),
       lat=st.floats(0, 0.05))
def test_command_is_arrival_minus_latency(t0, length, rate, lat):
    bank = NozzleBank(distance_ticks=750, valve_latency_s=lat, margin_ticks=5)
    cmd = EjectorScheduler(bank).command(1, t0, t0 + length, 100, 200, ticks_per_s=rate, issued_tick=t0 + length)
    lat_ticks = round(lat * rate)
    assert cmd.open_tick == t0 + 750 - 5 - lat_ticks
    assert cmd.close_tick - cmd.open_tick == length + 10
    assert cmd.late == (t0 + length > cmd.open_tick)


def test_region_fires_every_nozzle():
    bank = NozzleBank(n_nozzles=32)
    cmd = EjectorScheduler(bank).region(1000, 1127, ticks_per_s=5000, issued_tick=1130)
    assert (cmd.nozzle0, cmd.nozzle1, cmd.fragment_id) == (0, 31, -1)


def test_tick_clock_measures_the_belt():
    line = SimulatedLine(LineConfig(arrival_rate_hz=1, sprite_bank=2, speed_variation=0.02), seed=0)
    clock = TickClock(4000.0)            # deliberately wrong nominal rate
    for _ in range(40):
        b = line.next_block()
        clock.update(b.tick1, b.t_end_s)
    t1, t0 = line.time_of_tick(b.tick1), line.time_of_tick(b.tick1 - 128)
    true_rate = 128 / (t1 - t0)
    assert abs(clock.rate - true_rate) / true_rate < TOL["sorter.speed_rel"]


def test_bad_bank_parameters():
    with pytest.raises(ValueError, match="n_nozzles"):
        NozzleBank(n_nozzles=0)
    with pytest.raises(ValueError, match="valve_latency_s"):
        NozzleBank(valve_latency_s=-1)
    with pytest.raises(ValueError, match="tick1"):
        EjectorScheduler(NozzleBank()).command(0, 10, 5, 0, 1, ticks_per_s=5000, issued_tick=0)


def _jets_for_truth(latency_assumed_s, seed=2):
    """Commands from the fragments' truth (perfect vision), through the scheduler, on the valves."""
    cfg = LineConfig(arrival_rate_hz=150, sprite_bank=8, valve_jitter_s=0.0005, speed_variation=0.02)
    line = SimulatedLine(cfg, seed=seed)
    bank = cfg.nozzle_bank(valve_latency_s=latency_assumed_s)
    sched = EjectorScheduler(bank)
    clock = TickClock(cfg.line_rate_hz)
    pairs = []
    for _ in range(30):
        b = line.next_block()
        rate = clock.update(b.tick1, b.t_end_s)
        truth = line.take_truth(before_tick=b.tick1 + 1)
        cmds = [sched.command(t.id, t.tick0, t.tick1, t.col0, t.col1, ticks_per_s=rate, issued_tick=b.tick1)
                for t in truth]
        pairs += list(zip(truth, line.execute(cmds)))
    return cfg, pairs


def test_ejector_timing_against_the_simulated_belt():
    cfg, pairs = _jets_for_truth(0.010)
    D = cfg.nozzle_distance_ticks
    assert len(pairs) > 50
    for t, j in pairs:
        assert j.executed
        # air on over the whole fragment as it passes the nozzle line ...
        assert j.tick_on <= t.tick0 + D and j.tick_off >= t.tick1 + D
        # ... and not much earlier or later than the margin
        assert j.tick_on >= t.tick0 + D - TOL["sorter.early_ticks"]
        assert j.tick_off <= t.tick1 + D + TOL["sorter.early_ticks"]
        # across the belt: the nozzles span the fragment
        assert j.col_lo <= t.col0 and j.col_hi >= t.col1


def test_ignoring_the_valve_latency_fires_late():
    cfg, pairs = _jets_for_truth(0.0)          # the machine's valves take 10 ms
    D = cfg.nozzle_distance_ticks
    late = [j.tick_on - (t.tick0 + D) for t, j in pairs]
    # 10 ms at 1 m/s = 50 ticks late, minus the 6-tick margin: the leading edge is never covered
    assert min(late) > 30


def test_late_commands_are_not_executed():
    line = SimulatedLine(LineConfig(arrival_rate_hz=1, sprite_bank=2), seed=0)
    cmd = FireCommand(0, 0, 1, open_tick=100, close_tick=150, issued_tick=101.0)
    (j,) = line.execute([cmd])
    assert cmd.late and not j.executed
