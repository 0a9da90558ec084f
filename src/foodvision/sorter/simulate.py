"""Run the sorter on the simulated line and account for every fragment.

Data flows one way: :class:`~foodvision.sim.walnut_line.SimulatedLine` (the
source) -> :class:`~foodvision.sorter.pipeline.WalnutSorter` (the pipeline,
which sees only line blocks) -> fire commands -> the line's simulated valves
(:meth:`SimulatedLine.execute`) -> air jets.  Only then, after the fact, does
:class:`Accountant` compare the jets with the simulator's truth:

* a fragment is **ejected** when an executed jet covers it: its centroid
  column lies within the jet's nozzles and the jet is on when the centroid
  passes the nozzle line (tick ``centroid + distance_ticks``);
* ``shell_escapes``: shells not ejected; ``meat_lost``: meat ejected;
* ``mistimed_rejects``: executed per-object jets during which no fragment was
  under the nozzles (the jet's ticks at the nozzle line and its columns meet
  no fragment's extent): the air fired at empty belt.  Stricter,
  ``off_centre_jets``: jets that covered no fragment's centroid (a jet on the
  piece of a fragment cut by a bad block counts here, not as mistimed).
  Region rejects of bad blocks are counted apart (``region_rejects``);
* ``shell_pieces_per_ton_meat``: shell escapes per tonne of meat kept (the
  meat that passes), the buyers' figure.

Accounting is windowed (fragments and jets are settled once no later jet can
reach them), so memory stays flat over any run length.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from foodvision.sim.walnut_line import FragmentTruth, Jet, LineConfig, SimulatedLine
from foodvision.sorter.pipeline import SorterConfig, WalnutSorter

__all__ = ["Accountant", "simulate_sort"]


class Accountant:
    """Match executed jets with fragment truth, in a sliding window.

    Parameters
    ----------
    distance_ticks : int
        Camera line to nozzle line, ticks.
    """

    def __init__(self, distance_ticks: int) -> None:
        self.D = int(distance_ticks)
        self.keep_ticks = 2000
        self._accounted: set[int] = set()
        self._truth: list[FragmentTruth] = []
        self._jets: list[Jet] = []
        self.counts = {"truth_fragments": 0, "shells": 0, "meats": 0, "shell_escapes": 0, "meat_lost": 0,
                       "shells_ejected": 0, "meat_kept": 0, "mistimed_rejects": 0, "off_centre_jets": 0, "jets": 0, "region_jets": 0,
                       "not_executed": 0, "touching_fragments": 0, "chips": 0}
        self.mass = {"meat_kept_g": 0.0, "meat_lost_g": 0.0}
        self.escaped: list[dict[str, Any]] = []   # the last few escapes (bounded)

    def add_truth(self, truth: list[FragmentTruth]) -> None:
        self._truth.extend(truth)

    def add_jets(self, jets: list[Jet]) -> None:
        for j in jets:
            if j.executed:
                self._jets.append(j)
            else:
                self.counts["not_executed"] += 1

    @staticmethod
    def _covers(jets: list[Jet], rc: np.ndarray, cc: np.ndarray, D: int) -> np.ndarray:
        """(n_jets, n_truth) bool: jet covers the fragment's centroid."""
        if not jets or rc.size == 0:
            return np.zeros((len(jets), rc.size), bool)
        on = np.array([j.tick_on for j in jets])[:, None]
        off = np.array([j.tick_off for j in jets])[:, None]
        lo = np.array([j.col_lo for j in jets])[:, None]
        hi = np.array([j.col_hi for j in jets])[:, None]
        r = rc[None, :] + D
        return (on <= r) & (r <= off) & (lo <= cc[None, :]) & (cc[None, :] <= hi)

    @staticmethod
    def _under(jets: list[Jet], truth: list[FragmentTruth], D: int) -> np.ndarray:
        """(n_jets, n_truth) bool: the fragment's extent meets the jet (ticks at the nozzles and columns)."""
        if not jets or not truth:
            return np.zeros((len(jets), len(truth)), bool)
        on = np.array([j.tick_on for j in jets])[:, None]
        off = np.array([j.tick_off for j in jets])[:, None]
        lo = np.array([j.col_lo for j in jets])[:, None]
        hi = np.array([j.col_hi for j in jets])[:, None]
        t0 = np.array([t.tick0 for t in truth])[None, :] + D
        t1 = np.array([t.tick1 for t in truth])[None, :] + D
        c0 = np.array([t.col0 for t in truth])[None, :]
        c1 = np.array([t.col1 for t in truth])[None, :]
        return (on <= t1) & (t0 <= off) & (lo <= c1) & (c0 <= hi)

    def settle(self, horizon: float) -> None:
        """Finalise fragments with centroid before ``horizon`` and jets aimed before ``horizon - 400``.

        ``horizon`` must be such that no jet issued later can cover a fragment
        whose centroid is before it (the sorter's carry bounds this).  Settled
        fragments are kept ``keep_ticks`` longer so that the jets still open
        can be checked against them.
        """
        D = self.D
        truth_done = [t for t in self._truth if t.centroid[0] < horizon and t.id not in self._accounted]
        jets_done = [j for j in self._jets if j.tick_off - D < horizon - 400]
        if truth_done:
            rc = np.array([t.centroid[0] for t in truth_done])
            cc = np.array([t.centroid[1] for t in truth_done])
            hit = self._covers(self._jets, rc, cc, D).any(axis=0)
            for t, h in zip(truth_done, hit):
                self._account(t, bool(h))
                self._accounted.add(t.id)
        if jets_done:
            rc = np.array([t.centroid[0] for t in self._truth]) if self._truth else np.zeros(0)
            cc = np.array([t.centroid[1] for t in self._truth]) if self._truth else np.zeros(0)
            cov = self._covers(jets_done, rc, cc, D).any(axis=1)
            under = self._under(jets_done, self._truth, D).any(axis=1)
            for j, c, u in zip(jets_done, cov, under):
                self.counts["jets"] += 1
                if j.command.fragment_id < 0:
                    self.counts["region_jets"] += 1
                    continue
                if not u:
                    self.counts["mistimed_rejects"] += 1
                if not c:
                    self.counts["off_centre_jets"] += 1
            done_j = {id(j) for j in jets_done}
            self._jets = [j for j in self._jets if id(j) not in done_j]
        old = [t for t in self._truth if t.centroid[0] < horizon - self.keep_ticks]
        if old:
            for t in old:
                self._accounted.discard(t.id)
            self._truth = [t for t in self._truth if t.centroid[0] >= horizon - self.keep_ticks]

    def _account(self, t: FragmentTruth, ejected: bool) -> None:
        c = self.counts
        c["truth_fragments"] += 1
        c["chips"] += int(t.chip)
        c["touching_fragments"] += int(t.cluster != t.id)
        if t.label == "shell":
            c["shells"] += 1
            if ejected:
                c["shells_ejected"] += 1
            else:
                c["shell_escapes"] += 1
                if len(self.escaped) < 50:
                    self.escaped.append({"id": t.id, "subtype": t.subtype, "tick": round(t.centroid[0], 1),
                                         "col": round(t.centroid[1], 1), "size_mm": round(t.size_mm, 2),
                                         "chip": t.chip, "touching": t.cluster != t.id})
        else:
            c["meats"] += 1
            if ejected:
                c["meat_lost"] += 1
                self.mass["meat_lost_g"] += t.mass_g
            else:
                c["meat_kept"] += 1
                self.mass["meat_kept_g"] += t.mass_g

    def finish(self) -> None:
        self.settle(float("inf"))

    @property
    def pending(self) -> int:
        return len(self._truth) + len(self._jets)


def simulate_sort(seconds: float, seed: int, model: Any, *, line_config: LineConfig | None = None,
                  sorter_config: SorterConfig | None = None, audit: Any = None,
                  on_block: Callable[[WalnutSorter, dict], None] | None = None,
                  bank_overrides: dict | None = None) -> dict[str, Any]:
    """Run ``seconds`` of belt through the sorter and account for every fragment.

    Parameters
    ----------
    seconds : float
        Feeder time to simulate, s; the belt then runs on (feeder stopped)
        until every fragment has passed the camera, so that none is cut.
    seed : int
        Seed of the simulated line.
    model : WalnutModel
    line_config : LineConfig, optional
    sorter_config : SorterConfig, optional
    audit : AuditLog, optional
        Decision log.
    on_block : callable, optional
        Called after every block with the sorter and the running accounting
        (progress bars, the live dashboard).
    bank_overrides : dict, optional
        Change the nozzle bank the *sorter* is configured with (e.g. a wrong
        ``valve_latency_s``), to study mis-configuration; the line's physical
        valves keep theirs.

    Returns
    -------
    dict
        The JSON summary (keys of issue 8, see ``docs/sorter.md``).
    """
    if not float(seconds) > 0:
        raise ValueError(f"seconds must be > 0, got {seconds!r}")
    line = SimulatedLine(line_config or LineConfig(), seed=int(seed))
    cfg = line.config
    bank = cfg.nozzle_bank(**(bank_overrides or {}))
    sorter = WalnutSorter(model, bank, nominal_ticks_per_s=cfg.line_rate_hz, mm_per_px=cfg.mm_per_px,
                          config=sorter_config, audit=audit)
    warmup_s = sorter.warmup()      # before the belt starts: not part of the line's processing time
    acc = Accountant(cfg.nozzle_distance_ticks)
    n_blocks = int(np.ceil(float(seconds) * cfg.line_rate_hz / cfg.block_lines))
    carry = sorter.segmenter.max_object_lines + 2 * cfg.block_lines + 200
    wall0 = time.perf_counter()
    last_block = None
    i = 0
    while True:
        if i == n_blocks:
            line.stop_feeder()            # run-out: the belt runs on until every fragment has been imaged
        if i >= n_blocks and line.empty:
            break
        i += 1
        block = line.next_block()
        if block is None:
            continue
        last_block = block
        cmds = sorter.process(block)
        acc.add_jets(line.execute(cmds))
        acc.add_truth(line.take_truth(before_tick=line.imaged_ticks))
        acc.settle(line.imaged_ticks - carry)
        if on_block is not None:
            on_block(sorter, acc.counts)
    cmds = sorter.finish(last_block)
    acc.add_jets(line.execute(cmds))
    acc.add_truth(line.take_truth())
    acc.finish()
    wall = time.perf_counter() - wall0
    belt_s = line.imaged_ticks / cfg.line_rate_hz
    c = acc.counts
    proc = max(sorter.processing_seconds, 1e-12)
    objects = sorter.stats["objects"]
    kept_t = acc.mass["meat_kept_g"] / 1e6
    summary = {
        "fragments": objects,
        "fragments_per_s": objects / proc,
        "realtime_factor": belt_s / proc,
        "shells": c["shells"],
        "shell_escapes": c["shell_escapes"],
        "meats": c["meats"],
        "meat_lost": c["meat_lost"],
        "latency_ms_p99": sorter.latency.quantile(0.99),
        "decisions_logged": sorter.decisions_logged,
        "mistimed_rejects": c["mistimed_rejects"],
        "shell_pieces_per_ton_meat": (c["shell_escapes"] / kept_t) if kept_t > 0 else None,
        # --- extensions
        "truth_fragments": c["truth_fragments"],
        "arrival_rate_hz": c["truth_fragments"] / belt_s if belt_s > 0 else 0.0,
        "belt_seconds": belt_s,
        "processing_seconds": sorter.processing_seconds,
        "render_seconds": line.render_seconds,
        "warmup_seconds": warmup_s,
        "stage_seconds": dict(sorter.stage_seconds),
        "wall_seconds": wall,
        "latency_ms_p50": sorter.latency.quantile(0.5),
        "latency_ms_max": sorter.latency.max_seen,
        "rejected": sorter.stats["rejected"],
        "accepted": sorter.stats["accepted"],
        "reject_reasons": dict(sorter.reject_reasons),
        "late_decisions": sorter.stats["late"],
        "unejectable": sorter.stats["unejectable"],
        "region_rejects": sorter.stats["region_rejects"],
        "split_objects": sorter.stats["split_objects"],
        "shells_ejected": c["shells_ejected"],
        "meat_kept": c["meat_kept"],
        "meat_kept_g": acc.mass["meat_kept_g"],
        "meat_lost_g": acc.mass["meat_lost_g"],
        "meat_loss_mass_fraction": acc.mass["meat_lost_g"] / max(acc.mass["meat_lost_g"] + acc.mass["meat_kept_g"],
                                                                 1e-12),
        "jets": c["jets"],
        "off_centre_jets": c["off_centre_jets"],
        "commands_not_executed": c["not_executed"],
        "touching_fragments": c["touching_fragments"],
        "chips": c["chips"],
        "faults": len(line.faults),
        "threshold": sorter.threshold_,
        "model_sha256": sorter.model_sha256,
        "model_features": sorter.feature_names,
        "escapes": acc.escaped[:20],
        "seed": int(seed),
        "line": line.describe(),
    }
    for k, v in list(summary.items()):
        if isinstance(v, float) and not np.isfinite(v):
            summary[k] = None     # e.g. no latency measured: JSON has no NaN
    return summary
