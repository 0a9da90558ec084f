"""The simulated walnut line rendered in a producer process or beforehand plays back the inline line exactly."""

import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from foodvision.sim.line_process import PrerenderedLine, ProducedLine, n_blocks_of
from foodvision.sim.walnut_line import LineConfig, SimulatedLine

CFG = LineConfig(arrival_rate_hz=120, sprite_bank=6, bad_block_rate=0.25)
SECONDS = 0.4


def _drive(line, n_blocks):
    """The sequence of calls simulate_sort makes; returns what it saw."""
    seen = []
    i = 0
    while True:
        if i == n_blocks:
            line.stop_feeder()
        if i >= n_blocks and line.empty:
            break
        i += 1
        b = line.next_block()
        truth = line.take_truth(before_tick=line.imaged_ticks)
        seen.append((None if b is None else (b.tick0, b.t_end_s, b.index, b.image.copy()),
                     [(t.id, t.tick0, t.tick1, t.col0, t.subtype, t.mass_g) for t in truth], line.imaged_ticks))
    rest = [(t.id, t.tick1) for t in line.take_truth()]
    return seen, rest, list(line.faults)


def _same(a, b):
    (sa, ra, fa), (sb, rb, fb) = a, b
    assert len(sa) == len(sb) > 10
    for x, y in zip(sa, sb):
        assert (x[0] is None) == (y[0] is None)
        if x[0] is not None:
            assert x[0][:3] == y[0][:3]
            np.testing.assert_array_equal(x[0][3], y[0][3])
        assert x[1:] == y[1:]
    assert ra == rb and fa == fb


@pytest.mark.parametrize("kind", ["process", "prerender"])
def test_playback_is_the_inline_line(kind):
    n = n_blocks_of(CFG, SECONDS)
    ref = _drive(SimulatedLine(CFG, seed=4), n)
    assert any(s[0] is None for s in ref[0]) or ref[2]          # the faults are exercised
    line = ProducedLine(CFG, 4, n, slots=3) if kind == "process" else PrerenderedLine(CFG, 4, n)
    with line:
        got = _drive(line, n)
        # the valves run in this process, on the same stream as the inline line's
        from foodvision.sorter.ejector import FireCommand
        cmd = [FireCommand(1, 3, 5, 400, 450, 300.0, "shell")]
        j1, j2 = line.execute(cmd)[0], SimulatedLine(CFG, seed=4).execute(cmd)[0]
        assert (j1.tick_on, j1.tick_off) == (j2.tick_on, j2.tick_off)
        with pytest.raises(RuntimeError, match="more than the run's blocks"):
            line.next_block()
    _same(got, ref)


def test_producer_is_bounded_and_stops_when_closed():
    n = n_blocks_of(CFG, 2.0)
    line = ProducedLine(CFG, 1, n, slots=2)
    line.next_block()
    deadline = time.monotonic() + 60
    while line._ready.qsize() < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    assert line._ready.qsize() <= 2               # at most `slots` blocks ahead of the loop
    proc = line._proc
    line.close()
    assert not proc.is_alive()
    line.close()                                  # idempotent


def test_producer_ends_with_its_parent(tmp_path):
    code = textwrap.dedent("""
        import os, sys
        from foodvision.sim.line_process import ProducedLine
        from foodvision.sim.walnut_line import LineConfig
        if __name__ == "__main__":
            line = ProducedLine(LineConfig(sprite_bank=4), 0, 1000, slots=2)
            line.next_block()
            print(line._proc.pid, flush=True)
            os._exit(0)                           # no clean-up: the producer must notice on its own
    """)
    script = tmp_path / "parent.py"
    script.write_text(code)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    pid = int(out.stdout.split()[0])
    deadline = time.monotonic() + 30
    alive = True
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                state = fh.read().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            state = "gone"
        if state in ("gone", "Z", "X"):               # exited (a zombie waits for its new parent to reap it)
            alive = False
            break
        time.sleep(0.1)
    assert not alive, "the producer outlived its parent"


def test_slots_are_checked():
    with pytest.raises(ValueError, match="slots must be >= 2"):
        ProducedLine(CFG, 0, 3, slots=1)
