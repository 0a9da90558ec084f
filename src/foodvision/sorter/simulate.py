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

* ``meat_lost_by_cause``: each ejected meat fragment by the jet that took it:
  its own object's (``classifier``: scored shell; ``fail_safe_<reason>``),
  a neighbouring object's (``neighbour_jet``), or a bad block's
  (``region_reject``);
* ``operating_points``: the same run re-thresholded: each fragment is matched
  with the sorter's decision on the object covering its centroid; a fragment
  whose decision was made by the score (``shell``/``meat``, not late) is
  counted ejected at threshold ``t`` when its score is >= ``t`` (its actual
  jet outcome when the verdict does not change), every other fragment
  (fail-safe, late, region rejects) keeps its actual outcome.  The jets of
  other objects are held fixed, so these rows are estimates; the row of the
  threshold in use is exact;
* ``cascade``: a second sorting pass, from measured per-pass rates.  The
  simulated feeder draws physical fragments from a bank (``sprite_bank``),
  so the same fragment is imaged several times in a run with a new
  orientation, position, neighbours, light and noise: the pairs of looks at
  one fragment measure how correlated two passes are.  Both the
  independence product and the measured (correlated) estimate are given.

Accounting is windowed (fragments and jets are settled once no later jet can
reach them), so memory stays flat over any run length.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from foodvision._progress import Progress, report
from foodvision.io.observers import ObserverSet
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

    def __init__(self, distance_ticks: int, thresholds: Any = ()) -> None:
        self.D = int(distance_ticks)
        #: thresholds of the re-thresholded table (fixed size: memory stays flat)
        self.thresholds = np.asarray(sorted(set(float(t) for t in thresholds)), np.float64)
        k = self.thresholds.size
        self.at = {"shell_escapes": np.zeros(k, np.int64), "meat_lost": np.zeros(k, np.int64),
                   "meat_lost_g": np.zeros(k), "meat_kept_g": np.zeros(k)}
        self._decs: list[tuple[int, int, int, int, float, bool]] = []
        #: per physical fragment (sprite): [looks, ejected looks, mass per look]; bounded by the bank
        self.sprites: dict[str, list[float]] = {}
        self.keep_ticks = 2000
        self._accounted: set[int] = set()
        self._truth: list[FragmentTruth] = []
        self._jets: list[Jet] = []
        self.counts = {"truth_fragments": 0, "shells": 0, "meats": 0, "shell_escapes": 0, "meat_lost": 0,
                       "shells_ejected": 0, "meat_kept": 0, "mistimed_rejects": 0, "off_centre_jets": 0, "jets": 0,
                       "region_jets": 0, "not_executed": 0, "touching_fragments": 0, "chips": 0}
        self.mass = {"meat_kept_g": 0.0, "meat_lost_g": 0.0}
        self.escaped: list[dict[str, Any]] = []   # the last few escapes (bounded)
        self.thr_in_use: float | None = None       # the sorter's threshold (set by simulate_sort)
        #: meat ejected, by cause: {cause: [pieces, grams]} (see :meth:`_lost_cause`)
        self.meat_lost_by_cause: dict[str, list[float]] = {}

    def add_truth(self, truth: list[FragmentTruth]) -> None:
        self._truth.extend(truth)

    def add_decisions(self, decisions: list[Any]) -> None:
        """The sorter's decisions (box, score, whether the score decided) for the re-thresholded table."""
        for d in decisions:
            scored = d.reason in ("shell", "meat") and d.decision != "unejectable" and not d.late
            sc = d.score if d.score is not None else float("nan")
            self._decs.append((d.tick0, d.tick1, d.col0, d.col1, float(sc), bool(scored and math.isfinite(sc)),
                               int(d.fragment_id)))

    def _match(self, rc: np.ndarray, cc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Score, 'decided by the score' and id of the decision whose box holds each centroid
        (NaN, False, -1 if none)."""
        score = np.full(rc.size, np.nan)
        scored = np.zeros(rc.size, bool)
        fid = np.full(rc.size, -1, np.int64)
        if not self._decs or rc.size == 0:
            return score, scored, fid
        D = np.array([d[:4] for d in self._decs], np.float64)
        inside = ((D[:, 0][None] <= rc[:, None]) & (rc[:, None] <= D[:, 1][None]) &
                  (D[:, 2][None] <= cc[:, None]) & (cc[:, None] <= D[:, 3][None]))
        has = inside.any(axis=1)
        j = inside.argmax(axis=1)
        sv = np.array([d[4] for d in self._decs])
        ok = np.array([d[5] for d in self._decs])
        ids = np.array([d[6] for d in self._decs], np.int64)
        score[has] = sv[j[has]]
        scored[has] = ok[j[has]]
        fid[has] = ids[j[has]]
        return score, scored, fid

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
            cov = self._covers(self._jets, rc, cc, D)
            hit = cov.any(axis=0)
            score, scored, fid = self._match(rc, cc)
            for k, (t, h, sc, ok) in enumerate(zip(truth_done, hit, score, scored)):
                self._account(t, bool(h), float(sc), bool(ok))
                self._accounted.add(t.id)
                if h and t.label == "meat":
                    self._lost_cause([self._jets[i] for i in np.flatnonzero(cov[:, k])], int(fid[k]), t.mass_g)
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
        if self._decs and self._decs[0][1] < horizon - self.keep_ticks:
            self._decs = [d for d in self._decs if d[1] >= horizon - self.keep_ticks]

    def _lost_cause(self, jets: list[Jet], fid: int, mass_g: float) -> None:
        """Why a meat fragment was ejected: its own object's jet (by the reason of the decision:
        ``shell`` = the classifier, else the fail-safe reason), a neighbour's jet, or a region reject."""
        own = [j for j in jets if j.command.fragment_id == fid and fid >= 0]
        if own:
            why = own[0].command.reason.split(":")[0].split(" (")[0]
            key = "classifier" if why == "shell" else f"fail_safe_{why}"
        elif any(j.command.fragment_id >= 0 for j in jets):
            key = "neighbour_jet"
        else:
            key = "region_reject"
        r = self.meat_lost_by_cause.setdefault(key, [0, 0.0])
        r[0] += 1
        r[1] += mass_g

    def _account(self, t: FragmentTruth, ejected: bool, score: float = float("nan"), scored: bool = False) -> None:
        if self.thresholds.size:
            if scored and self.thr_in_use is not None:
                now = score >= self.thr_in_use
                alt = score >= self.thresholds
                ej = np.where(alt == now, ejected, alt)       # the verdict changes: its own jet fires or not
            else:
                ej = np.full(self.thresholds.size, ejected)   # fail-safe, late, region: unchanged
            if t.label == "shell":
                self.at["shell_escapes"] += ~ej
            else:
                self.at["meat_lost"] += ej
                self.at["meat_lost_g"] += ej * t.mass_g
                self.at["meat_kept_g"] += ~ej * t.mass_g
        if t.sprite:
            r = self.sprites.setdefault(t.sprite, [0, 0, t.mass_g, t.label == "shell"])
            r[0] += 1
            r[1] += int(ejected)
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
                  bank_overrides: dict | None = None, progress: Progress | None = None,
                  observers: Any = None, line: Any = None,
                  actuator: Callable[[SimulatedLine], Any] | None = None, render: str = "inline",
                  render_slots: int = 32) -> dict[str, Any]:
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
        (the live dashboard).
    bank_overrides : dict, optional
        Change the nozzle bank the *sorter* is configured with (e.g. a wrong
        ``valve_latency_s``), to study mis-configuration; the line's physical
        valves keep theirs.
    progress : callable, optional
        ``progress(done, total)`` (:mod:`foodvision._progress`) after every
        block of the feeder's ``seconds``: blocks done and
        ``ceil(seconds * line rate / block lines)``.  The run-out blocks that
        follow (belt running on, feeder stopped) are not counted.
    line : SimulatedLine-like, optional
        The line to run (default: a new ``SimulatedLine(line_config, seed)``), e.g. a
        :class:`foodvision.sim.camera_feed.CameraFedLine` whose blocks come through a
        camera stack; ``line_config`` is then ignored.
    observers : iterable of LineObserver, optional
        Told of the run's start, every block's decisions, fire commands and running
        counts, and the final summary (:mod:`foodvision.io.observers`); a failing
        observer is logged and never stops the line.
    actuator : callable, optional
        ``actuator(line)`` returns the object that executes the fire commands
        instead of the line's own valves (e.g. through a PLC,
        :class:`foodvision.plc.loop.WalnutPlcActuator`): its ``execute(cmds)``
        returns the jets actuated so far, ``finish()`` the rest,
        ``extra_carry_ticks`` how much later the accounting may settle, and
        ``summary()`` the summary's ``plc`` block.
    render : {"inline", "process", "prerender"}
        Without ``line``: render the simulated belt in the loop (the default), in a
        producer process at most ``render_slots`` blocks ahead
        (:class:`foodvision.sim.line_process.ProducedLine`), or every block before the
        loop (:class:`~foodvision.sim.line_process.PrerenderedLine`).  The blocks and the
        decisions are the same; only where the rendering time goes differs
        (``render_wait_seconds``: the loop's wait for blocks; ``loop_fragments_per_s``:
        fragments over the loop's wall time).
    render_slots : int
        Blocks the producer process may render ahead (``render="process"``).

    Returns
    -------
    dict
        The JSON summary (its keys are listed in ``docs/sorter.md``, "Accounting").
    """
    if not float(seconds) > 0:
        raise ValueError(f"seconds must be > 0, got {seconds!r}")
    own_line = None
    if line is None:
        line = own_line = _new_line(line_config or LineConfig(), int(seed), seconds, render, render_slots)
    cfg = line.config
    bank = cfg.nozzle_bank(**(bank_overrides or {}))
    sorter = WalnutSorter(model, bank, nominal_ticks_per_s=cfg.line_rate_hz, mm_per_px=cfg.mm_per_px,
                          config=sorter_config, audit=audit)
    warmup_s = sorter.warmup()      # before the belt starts: not part of the line's processing time
    targets = _table_targets(model)
    acc = Accountant(cfg.nozzle_distance_ticks, thresholds=[t for _, t in targets] + [sorter.threshold_])
    acc.thr_in_use = sorter.threshold_
    n_blocks = int(np.ceil(float(seconds) * cfg.line_rate_hz / cfg.block_lines))
    carry = sorter.segmenter.max_object_lines + 2 * cfg.block_lines + 200
    act = actuator(line) if actuator is not None else None
    execute = act.execute if act is not None else line.execute
    carry += int(getattr(act, "extra_carry_ticks", 0))
    obs = ObserverSet(observers)
    obs.run_start({"line": "walnut", "seed": int(seed), "model_sha256": sorter.model_sha256,
                   "threshold": sorter.threshold_, "line_rate_hz": cfg.line_rate_hz})
    recent = deque(maxlen=sorter.segmenter.max_object_lines // cfg.block_lines + 3)   # blocks for reject crops
    wall0, cpu0 = time.perf_counter(), time.process_time()
    last_block = None
    i = 0
    while True:
        if i == n_blocks:
            line.stop_feeder()            # run-out: the belt runs on until every fragment has been imaged
        if i >= n_blocks and line.empty:
            break
        i += 1
        block = line.next_block()
        if block is None:                 # a dropped block: nothing to process
            if i <= n_blocks:
                report(progress, i, n_blocks)
            continue
        last_block = block
        cmds = sorter.process(block)
        acc.add_decisions(sorter.last_decisions)
        acc.add_jets(execute(cmds))
        acc.add_truth(line.take_truth(before_tick=line.imaged_ticks))
        acc.settle(line.imaged_ticks - carry)
        if obs:
            recent.append(block)
            obs.decisions(sorter.last_decisions)
            obs.commands(cmds)
            _reject_images(obs, sorter, recent)
            obs.status({"state": "running", "tick": int(line.imaged_ticks), "fragments": sorter.stats["objects"],
                        "rejected": sorter.stats["rejected"], "accepted": sorter.stats["accepted"],
                        "reject_reasons": dict(sorter.reject_reasons), **acc.counts})
        if on_block is not None:
            on_block(sorter, acc.counts)
        if i <= n_blocks:
            report(progress, i, n_blocks)
    cmds = sorter.finish(last_block)
    if obs:
        obs.decisions(sorter.last_decisions)
        obs.commands(cmds)
        _reject_images(obs, sorter, recent)
    acc.add_decisions(sorter.last_decisions)
    acc.add_jets(execute(cmds))
    if act is not None:
        acc.add_jets(act.finish())
    acc.add_truth(line.take_truth())
    acc.finish()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    if hasattr(own_line, "close"):
        own_line.close()              # the producer process, if any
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
        "loop_fragments_per_s": objects / max(wall, 1e-12),
        "loop_cpu_seconds": cpu,          # this process's CPU time in the loop (all its threads)
        "render": getattr(line, "render_mode", "inline"),
        "render_wait_seconds": getattr(line, "wait_seconds", line.render_seconds),
        "latency_ms_p50": sorter.latency.quantile(0.5),
        "latency_ms_max": sorter.latency.max_seen,
        "rejected": sorter.stats["rejected"],
        "accepted": sorter.stats["accepted"],
        "reject_reasons": dict(sorter.reject_reasons),
        "late_decisions": sorter.stats["late"],
        "unejectable": sorter.stats["unejectable"],
        "region_rejects": sorter.stats["region_rejects"],
        "unejectable_regions": sorter.stats["unejectable_regions"],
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
        "shell_escape_rate": c["shell_escapes"] / c["shells"] if c["shells"] else None,
        "shell_escape_rate_95_upper": _poisson_upper(c["shell_escapes"], c["shells"]),
        "shell_pieces_per_ton_meat_95_upper": (_poisson_upper(c["shell_escapes"], c["shells"]) * c["shells"] / kept_t
                                               if kept_t > 0 and c["shells"] else None),
        "meat_lost_by_cause": {k: {"pieces": int(v[0]), "grams": v[1],
                                   "mass_fraction": v[1] / max(acc.mass["meat_lost_g"] + acc.mass["meat_kept_g"],
                                                               1e-12)}
                               for k, v in sorted(acc.meat_lost_by_cause.items())},
        "operating_points": _operating_points(acc, model, targets, sorter.threshold_),
        "cascade": cascade_estimates(acc.sprites, c["shells"], acc.mass["meat_kept_g"] + acc.mass["meat_lost_g"]),
        "escapes": acc.escaped[:20],
        "seed": int(seed),
        "line": line.describe(),
    }
    if act is not None:
        summary["plc"] = act.summary()
    summary = _json_clean(summary)     # e.g. no latency measured: JSON has no NaN
    obs.run_end(summary)
    return summary


def _new_line(config: LineConfig, seed: int, seconds: float, render: str, slots: int) -> Any:
    """The simulated line of a run, rendered ``render`` (see :func:`simulate_sort`)."""
    from foodvision.sim.line_process import RENDER_MODES, PrerenderedLine, ProducedLine, n_blocks_of

    if render not in RENDER_MODES:
        raise ValueError(f"render must be one of {', '.join(RENDER_MODES)}, got {render!r}")
    if render == "inline":
        return SimulatedLine(config, seed=seed)
    cls = ProducedLine if render == "process" else PrerenderedLine
    kw = {"slots": int(slots)} if render == "process" else {}
    return cls(config, seed, n_blocks_of(config, seconds), **kw)


def _reject_images(obs: ObserverSet, sorter: WalnutSorter, blocks: deque) -> None:
    """Tell the observers of the last block's rejects with their grey crops, cut from the recent blocks
    (a copy of the object's rows and columns only; no encoding here: this runs on the line)."""
    for d in sorter.last_decisions:
        if d.decision != "reject":
            continue
        rows = [b.image[max(d.tick0 - b.tick0, 0):d.tick1 - b.tick0 + 1, d.col0:d.col1 + 1]
                for b in blocks if b.tick0 <= d.tick1 and b.tick1 >= d.tick0]
        if not rows:
            continue
        cmd = d.command
        obs.reject_image({"line": "walnut", "id": int(d.fragment_id), "tick": int(round(d.centroid[0])),
                          "col": round(float(d.centroid[1]), 1), "score": d.score, "threshold": sorter.threshold_,
                          "reason": d.reason, "nozzles": None if cmd is None else [int(cmd.nozzle0), int(cmd.nozzle1)],
                          "latency_ms": round(float(d.latency_ms), 3), "image": np.concatenate(rows)})


def _json_clean(v: Any) -> Any:
    from foodvision.io.jsonfile import to_jsonable
    return to_jsonable(v, nonfinite="null")


#: out-of-fold shell-recall targets of the re-thresholded table
TABLE_TARGETS = (0.98, 0.99, 0.995, 0.998, 1.0)


def _table_targets(model: Any) -> list[tuple[float, float]]:
    """(target, threshold) pairs from the model's out-of-fold ROC (empty without one)."""
    out = []
    for t in TABLE_TARGETS:
        try:
            out.append((t, float(model.threshold_for_shell_recall(t))))
        except Exception:  # noqa: BLE001 - a model without out-of-fold scores has no table
            return []
    return out


def _poisson_upper(k: int, n: int, conf: float = 0.95) -> float | None:
    """One-sided upper confidence bound of a rate of ``k`` events in ``n`` trials (Poisson, exact)."""
    if not n:
        return None
    from scipy.stats import chi2

    return float(chi2.ppf(conf, 2 * (k + 1)) / 2 / n)


def _operating_points(acc: Accountant, model: Any, targets: list[tuple[float, float]], thr: float) -> list[dict]:
    """The re-thresholded table (see the module docstring): one row per threshold, loosest first."""
    c = acc.counts
    rows = []
    tgt = {round(t, 12): a for a, t in targets}
    for k, t in enumerate(acc.thresholds):
        esc, lost = int(acc.at["shell_escapes"][k]), int(acc.at["meat_lost"][k])
        kept_g, lost_g = float(acc.at["meat_kept_g"][k]), float(acc.at["meat_lost_g"][k])
        try:
            oof = model.operating_point(float(t))
        except Exception:  # noqa: BLE001
            oof = {"shell_recall": None, "meat_loss": None}
        rows.append({"threshold": float(t), "in_use": bool(abs(t - thr) < 1e-12),
                     "oof_target_shell_recall": tgt.get(round(float(t), 12)),
                     "oof_shell_recall": oof["shell_recall"], "oof_meat_loss": oof["meat_loss"],
                     "shells": c["shells"], "shell_escapes": esc,
                     "shell_recall": 1 - esc / c["shells"] if c["shells"] else None,
                     "meats": c["meats"], "meat_lost": lost,
                     "meat_loss_mass_fraction": lost_g / max(kept_g + lost_g, 1e-12),
                     "shell_pieces_per_ton_meat": esc / (kept_g / 1e6) if kept_g > 0 else None})
    return rows


def cascade_estimates(sprites: dict[str, list[float]], n_shells: int, meat_g: float) -> dict[str, Any]:
    """A second sorting pass estimated from measured per-pass rates.

    Parameters
    ----------
    sprites : dict
        Per physical fragment: ``[looks, ejected looks, mass per look (g), is_shell]``
        (:attr:`Accountant.sprites`).
    n_shells : int
        Shells per pass-1 stream (to scale the escape rate to pieces).
    meat_g : float
        Meat mass of the pass-1 stream, g.

    Returns
    -------
    dict
        ``pass1`` rates (over the fragments seen at least twice: the ones whose
        pairs of looks measure the correlation), the conditional rates of a
        second look at the same fragment, and two cascades, each under
        independence and with the measured correlation:
        ``resort_accepts`` (pass 2 on pass 1's accepted stream: fewer shell
        escapes, more meat lost) and ``resort_rejects`` (pass 2 on the rejects,
        its accepts rejoin the product: meat recovered, more shell escapes).
        Shell pieces per ton scale the escape rate by ``n_shells`` over the
        meat mass kept.  Meat rates are mass-weighted.
    """
    def pairs(rows: list[list[float]], w: bool) -> tuple[float, float, float, float]:
        # ordered pairs of distinct looks at one fragment: both ejected, both passed, first passed then
        # ejected; and the marginal rate of passing, weighted like the pairs
        ee = pp = pe = tot = 0.0
        for n, e, m, _ in rows:
            wt = m if w else 1.0
            p = n - e
            ee += wt * e * (e - 1)
            pp += wt * p * (p - 1)
            pe += wt * p * e
            tot += wt * n * (n - 1)
        return ee / tot, pp / tot, pe / tot, tot

    shells = [r for r in sprites.values() if r[3] and r[0] >= 2]
    meats = [r for r in sprites.values() if not r[3] and r[0] >= 2]
    out: dict[str, Any] = {
        "method": "pairs of looks at the same physical fragment (the simulated feeder's sprite bank re-images each "
                  "fragment with a new orientation, position, neighbours, light and noise); a real second pass "
                  "would also see a new pose, so the correlated estimate is the relevant one",
        "fragments_seen_twice": {"shell": len(shells), "meat": len(meats)},
    }
    if not shells or not meats:
        out["note"] = "too few fragments seen twice for a cascade estimate"
        return out
    s_ee, s_pp, s_pe, s_tot = pairs(shells, False)          # shells: e = ejected (good), p = passed (escape)
    m_ee, m_pp, m_pe, m_tot = pairs(meats, True)            # meat: e = ejected (lost), p = passed (kept)
    esc = s_pp + s_pe                                       # P(shell escapes one pass)
    loss = m_ee + m_pe                                      # P(meat lost in one pass), mass-weighted
    esc_given_esc = s_pp / esc if esc > 0 else 0.0
    esc_given_rej = s_pe / (1 - esc) if esc < 1 else 0.0
    loss_given_loss = m_ee / loss if loss > 0 else 0.0
    loss_given_kept = m_pe / (1 - loss) if loss < 1 else 0.0

    def row(e: float, l: float) -> dict[str, Any]:
        kept_t = meat_g * (1 - l) / 1e6
        return {"shell_escape_rate": e, "meat_loss_mass_fraction": l,
                "shell_pieces_per_ton_meat": e * n_shells / kept_t if kept_t > 0 else None}

    # evidence behind the conditional escape rate: escaped looks, and a rough one-sided 95 % bound
    # on P(escape | escaped) from the (escaped, other look) pairs (pairs of one fragment are not
    # independent trials: a rough bound, not an exact one)
    esc_looks = int(sum(n - e for n, e, _, _ in shells))
    esc_other = int(sum((n - e) * (n - 1) for n, e, _, _ in shells))
    esc_twice = int(sum((n - e) * (n - e - 1) for n, e, _, _ in shells))
    eg_upper = min(1.0, _poisson_upper(esc_twice, esc_other) or 1.0) if esc_other else 1.0
    out.update({
        "evidence": {"escaped_looks": esc_looks, "escaped_then_escaped_pairs": esc_twice,
                     "escaped_then_any_pairs": esc_other, "p_escape_given_escaped_95_upper": eg_upper},
        "pass1": {"shell_escape_rate": esc, "meat_loss_mass_fraction": loss},
        "second_look": {"p_escape_given_escaped": esc_given_esc, "p_escape_given_rejected": esc_given_rej,
                        "p_lost_given_lost": loss_given_loss, "p_lost_given_kept": loss_given_kept},
        "correlated": esc_given_esc > esc * 1.5 or loss_given_loss > loss * 1.5,
        "resort_accepts": {"independent": row(esc * esc, loss + (1 - loss) * loss),
                           "measured": row(esc * esc_given_esc, loss + (1 - loss) * loss_given_kept),
                           "measured_95_upper": row(esc * eg_upper, loss + (1 - loss) * loss_given_kept)},
        "resort_rejects": {"independent": row(esc + (1 - esc) * esc, loss * loss),
                           "measured": row(esc + (1 - esc) * esc_given_rej, loss * loss_given_loss)},
    })
    return out
