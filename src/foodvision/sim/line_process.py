"""The simulated walnut line rendered off the sorter's critical path: in a producer process, or beforehand.

:class:`SimulatedLine` renders each block when the loop asks for it, on the
loop's own core: at the default line (1 m/s, 200 fragments/s, 1500-pixel
lines) rendering takes about three times as long as sorting.  Two sources
with the same interface take it off the loop:

* :class:`ProducedLine` renders in a child process (``spawn``) that runs
  ahead of the loop by at most ``slots`` blocks, writing each image into a
  ring of shared-memory slots (:mod:`multiprocessing.shared_memory`) and
  sending its encoder count, timestamp and the truth of the fragments it
  placed through a queue.  The ring bounds memory; the child stops when the
  run's last block is rendered, when :meth:`ProducedLine.close` is called or
  when its parent is gone.
* :class:`PrerenderedLine` renders every block before the loop starts
  (memory grows with the run: for benchmarks and short runs).

Both play back exactly the sequence :class:`SimulatedLine` gives the loop of
:func:`foodvision.sorter.simulate.simulate_sort` for ``n_blocks`` blocks (the
feeder stops after block ``n_blocks``, the belt runs on until it is empty),
so the blocks, the truth and the decisions are the same as when rendering
inline.  The valves (:meth:`execute`) and the belt's time base run in the
parent, on a :class:`SimulatedLine` of the same configuration and seed (its
valve jitter is drawn from its own stream).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import queue
import time
import traceback
from collections import deque
from collections.abc import Iterator
from typing import Any

import numpy as np

from foodvision.sim.walnut_line import FragmentTruth, Jet, LineConfig, SimulatedLine

__all__ = ["ProducedLine", "PrerenderedLine", "line_steps", "RENDER_MODES"]

#: how ``walnut sort --simulate`` renders the belt: in the loop, in a producer process, or before the loop
RENDER_MODES = ("inline", "process", "prerender")


def line_steps(line: SimulatedLine, n_blocks: int) -> Iterator[tuple]:
    """The blocks of the sorter loop's sequence, with what the loop reads from the line after each.

    Yields ``(block, new_truth, new_faults, empty, imaged_ticks, render_seconds)`` per block:
    ``block`` is a :class:`~foodvision.sorter.stream.LineBlock` or None (dropped), ``new_truth``
    the fragments placed since the previous step, ``empty`` the line's :attr:`SimulatedLine.empty`
    after the block.  The sequence is that of ``simulate_sort``: the feeder stops before block
    ``n_blocks + 1``; blocks go on until the belt is empty.
    """
    i = 0
    n_faults = 0
    while True:
        if i == n_blocks:
            line.stop_feeder()
        if i >= n_blocks and line.empty:
            return
        i += 1
        block = line.next_block()
        new = list(line._truth)          # every fragment placed so far and not sent (the playback filters)
        line._truth.clear()
        faults = line.faults[n_faults:]
        n_faults = len(line.faults)
        yield block, new, list(faults), line.empty, line.imaged_ticks, line.render_seconds


class _PlaybackLine:
    """The part of :class:`SimulatedLine` the sorter loop uses, fed by recorded steps."""

    render_mode = "inline"

    def __init__(self, config: LineConfig, seed: int, n_blocks: int) -> None:
        self.config = config
        self.seed = int(seed)
        self.n_blocks = int(n_blocks)
        self._twin = SimulatedLine(config, seed=seed)      # valves and time base, in this process
        self._truth: deque[FragmentTruth] = deque()
        self._tick = 0
        self._empty = True
        self.faults: list[tuple[int, int, str]] = []
        self.render_seconds = 0.0
        #: seconds the loop waited for a block (0 when the renderer keeps ahead)
        self.wait_seconds = 0.0
        self.feeding = True
        self._done = False

    # -- what the loop reads
    def stop_feeder(self) -> None:
        self.feeding = False

    @property
    def empty(self) -> bool:
        return self._empty

    @property
    def imaged_ticks(self) -> int:
        return self._tick

    @property
    def ticks_per_s(self) -> float:
        return self.config.line_rate_hz

    def time_of_tick(self, tick: Any) -> Any:
        return self._twin.time_of_tick(tick)

    def tick_at_time(self, t: Any) -> Any:
        return self._twin.tick_at_time(t)

    def speed_m_s(self, t: float) -> float:
        return self._twin.speed_m_s(t)

    def execute(self, commands: list[Any]) -> list[Jet]:
        return self._twin.execute(commands)

    def take_truth(self, before_tick: int | None = None) -> list[FragmentTruth]:
        limit = self._tick if before_tick is None else min(int(before_tick), self._tick)
        out, keep = [], deque()
        while self._truth:
            f = self._truth.popleft()
            (out if f.tick1 < limit else keep).append(f)
        self._truth = keep
        return out

    def describe(self) -> dict[str, Any]:
        return {**self._twin.describe(), "render": self.render_mode}

    def _apply(self, step: tuple) -> Any:
        block, new, faults, empty, ticks, render_s = step
        self._truth.extend(new)
        self.faults.extend(faults)
        self._empty, self._tick, self.render_seconds = bool(empty), int(ticks), float(render_s)
        return block

    def next_block(self) -> Any:
        t0 = time.perf_counter()
        step = self._next_step()
        self.wait_seconds += time.perf_counter() - t0
        if step is None:
            raise RuntimeError(f"the simulated line was asked for more than the run's blocks ({self.n_blocks} "
                               "with the run-out); it plays back the sequence of simulate_sort only")
        return self._apply(step)

    def _next_step(self) -> tuple | None:  # pragma: no cover - overridden
        raise NotImplementedError

    def close(self) -> None:
        self._done = True

    def __enter__(self) -> _PlaybackLine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PrerenderedLine(_PlaybackLine):
    """Every block of a run rendered before the loop starts (in this process).

    Parameters
    ----------
    config : LineConfig
    seed : int
    n_blocks : int
        Blocks of the run (the run-out blocks until the belt is empty follow).

    Notes
    -----
    Memory grows with the run (one ``block_lines x width_px`` image per block:
    75 MB for 10 s of the default line); :class:`ProducedLine` is bounded.
    """

    render_mode = "prerender"

    def __init__(self, config: LineConfig, seed: int, n_blocks: int) -> None:
        super().__init__(config, seed, n_blocks)
        self._steps = deque(line_steps(SimulatedLine(config, seed=seed), self.n_blocks))

    def _next_step(self) -> tuple | None:
        return self._steps.popleft() if self._steps else None


def _produce(config: LineConfig, seed: int, n_blocks: int, shm_name: str, slots: int, free: Any, ready: Any,
             parent_pid: int) -> None:  # pragma: no cover - runs in the child process
    """Child process: render the run's blocks into the shared slots, in order."""
    from multiprocessing import shared_memory

    shm = shared_memory.SharedMemory(name=shm_name)
    ring = None
    try:
        n, w = config.block_lines, config.width_px
        ring = np.ndarray((slots, n, w), np.uint8, buffer=shm.buf)
        for block, new, faults, empty, ticks, render_s in line_steps(SimulatedLine(config, seed=seed), n_blocks):
            while True:
                try:
                    slot = free.get(timeout=0.5)
                    break
                except queue.Empty:
                    if os.getppid() != parent_pid:
                        return                     # the parent is gone: stop
            if slot is None:
                return                             # closed by the parent
            meta = None
            if block is not None:
                ring[slot] = block.image
                meta = (int(block.tick0), float(block.t_end_s), int(block.index))
            ready.put(("block", slot, meta, new, faults, empty, ticks, render_s))
        ready.put(("end",))
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises it
        ready.put(("error", traceback.format_exc()))
    finally:
        del ring
        shm.close()


class ProducedLine(_PlaybackLine):
    """The simulated line rendered by a producer process, at most ``slots`` blocks ahead of the loop.

    Parameters
    ----------
    config : LineConfig
    seed : int
    n_blocks : int
        Blocks of the run (the run-out blocks until the belt is empty follow).
    slots : int
        Blocks of the shared-memory ring (the producer's lead); >= 2.
    start_timeout_s : float
        Seconds to wait for the producer's first block before raising.

    Notes
    -----
    The child is started with ``spawn`` (no copy of the parent's threads) and is
    a daemon; it also exits when its parent disappears.  Use it as a context
    manager or call :meth:`close`.
    """

    render_mode = "process"

    def __init__(self, config: LineConfig, seed: int, n_blocks: int, *, slots: int = 32,
                 start_timeout_s: float = 120.0) -> None:
        from multiprocessing import shared_memory

        super().__init__(config, seed, n_blocks)
        if int(slots) < 2:
            raise ValueError(f"slots must be >= 2 (blocks the producer may render ahead), got {slots!r}")
        self.slots = int(slots)
        self.start_timeout_s = float(start_timeout_s)
        n, w = config.block_lines, config.width_px
        self._shm = shared_memory.SharedMemory(create=True, size=self.slots * n * w)
        self._ring = np.ndarray((self.slots, n, w), np.uint8, buffer=self._shm.buf)
        ctx = mp.get_context("spawn")
        self._free, self._ready = ctx.Queue(), ctx.Queue()
        for k in range(self.slots):
            self._free.put(k)
        self._proc = ctx.Process(target=_produce, name="foodvision-line-producer", daemon=True,
                                 args=(config, int(seed), self.n_blocks, self._shm.name, self.slots, self._free,
                                       self._ready, os.getpid()))
        self._proc.start()
        self._first = True

    def _next_step(self) -> tuple | None:
        if self._done:
            return None
        deadline = time.monotonic() + (self.start_timeout_s if self._first else 60.0)
        while True:
            try:
                msg = self._ready.get(timeout=0.5)
                break
            except queue.Empty:
                if not self._proc.is_alive():
                    raise RuntimeError(f"the line producer process ended (exit code {self._proc.exitcode}) "
                                       "before the run's last block") from None
                if time.monotonic() > deadline:
                    raise RuntimeError("the line producer process sent no block in time") from None
        self._first = False
        if msg[0] == "end":
            self._done = True
            return None
        if msg[0] == "error":
            self._done = True
            raise RuntimeError(f"the line producer process failed:\n{msg[1]}")
        _, slot, meta, new, faults, empty, ticks, render_s = msg
        block = None
        if meta is not None:
            from foodvision.sorter.stream import LineBlock

            block = LineBlock(meta[0], self._ring[slot].copy(), meta[1], meta[2])
        self._free.put(slot)
        return block, new, faults, empty, ticks, render_s

    def close(self) -> None:
        """Stop the producer (if still running) and free the shared memory."""
        if getattr(self, "_shm", None) is None:
            return
        self._done = True
        try:
            for _ in range(self.slots):
                self._free.put(None)
        except (OSError, ValueError):
            pass
        self._proc.join(timeout=5)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=5)
        for q in (self._free, self._ready):
            q.cancel_join_thread()
            q.close()
        del self._ring
        self._shm.close()
        self._shm.unlink()
        self._shm = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def n_blocks_of(config: LineConfig, seconds: float) -> int:
    """Blocks of ``seconds`` of belt (the count ``simulate_sort`` runs before the run-out)."""
    return int(math.ceil(float(seconds) * config.line_rate_hz / config.block_lines))
