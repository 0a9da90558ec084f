"""The whole loop in simulation: the twin's belt, the real protocol stack, the PLC simulator.

:class:`WalnutPlcActuator` replaces the simulated line's valves
(:meth:`foodvision.sim.walnut_line.SimulatedLine.execute`) in
:func:`foodvision.sorter.simulate.simulate_sort` (its ``actuator`` argument):
for every block it

1. drives the PLC's encoder to the belt's count (the simulated belt's encoder
   is the PLC's counter);
2. turns the sorter's fire commands into :class:`~foodvision.plc.actions.AirJet`
   actions and hands them to the :class:`~foodvision.plc.link.PlcLink`;
3. before the belt moves on, waits (bounded) until the link has settled
   every command whose deadline the belt is about to pass (pipelined
   lockstep: the simulated belt never runs ahead of the network, and
   commands further ahead stay in flight; when the link is down it does not
   wait);
4. returns, for the accounting, the jets the PLC simulator **actuated** up to
   the belt's count, and the fail-safe fallback (the dump gate over the
   region: every nozzle over the action's ticks) for every action that could
   not reach the PLC in time;
5. appends the link's records (each command with what the PLC acknowledged)
   to the sorter's audit log.

:class:`PoultryPlcObserver` does the same for the poultry inspector through
the observer interface (:mod:`foodvision.io.observers`): every rejected
product becomes a :class:`~foodvision.plc.actions.ProductReject` at the
reject gate (``gate_distance_ticks`` downstream); a product whose reject
cannot reach the PLC in time is stopped (fail-safe) and counted.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from typing import Any

from foodvision.io.observers import LineObserver
from foodvision.plc.actions import AirJet, ProductReject

__all__ = ["WalnutPlcActuator", "PoultryPlcObserver", "PlcSession", "plc_actuator", "plc_observer"]


class PlcSession:
    """A link to a PLC at ``uri``, optionally with a PLC simulator served at ``uri``.

    Parameters
    ----------
    uri : str
        ``opc.tcp://HOST:PORT`` or ``modbus+tcp://HOST:PORT``.
    simulate : bool
        Serve a PLC simulator at ``uri`` (port 0: a free port) and let the
        simulated belt drive its encoder.
    margin_ticks : int
        Required encoder margin at arrival.
    timeout_s : float
        Per-request timeout of the transport.
    backoff_s, backoff_max_s : float
        Reconnection backoff of the link, s.
    isolate : bool
        Run the simulator and the link in child processes
        (:mod:`foodvision.plc._proc`), off this process's interpreter, as a
        real PLC and a network stack cost the vision computer nothing (the
        default).  False: both run as threads of this process.

    Notes
    -----
    The vision side's encoder for the link's deadlines is the belt's count
    given to :meth:`drive` (the shared encoder input); in a session without
    isolation and with a simulator it is the simulator's counter.
    """

    def __init__(self, uri: str, *, simulate: bool = False, margin_ticks: int = 0, timeout_s: float = 1.0,
                 backoff_s: float = 0.05, backoff_max_s: float = 1.0, isolate: bool = True) -> None:
        from foodvision.plc.link import PlcLink, connect_transport, parse_plc_uri, plc_uri

        proto, host, port = parse_plc_uri(uri)
        self.isolated = bool(isolate)
        self.simulator: Any = None
        self.link: Any = None
        try:
            if simulate:
                if self.isolated:
                    from foodvision.plc._proc import SimulatorProcess

                    self.simulator = SimulatorProcess(proto, host, port).start()
                else:
                    from foodvision.plc.simulator import PlcCore, PlcSimulator

                    self.simulator = PlcSimulator(proto, host, port, core=PlcCore()).start()
                port = self.simulator.port
            self.uri = plc_uri(proto, host, port)
            if self.isolated:
                from foodvision.plc._proc import LinkProcess

                self.link = LinkProcess(self.uri, timeout_s=timeout_s, margin_ticks=margin_ticks,
                                        backoff_s=backoff_s, backoff_max_s=backoff_max_s)
            else:
                core = self.simulator.core if self.simulator is not None else None
                self.link = PlcLink(connect_transport(self.uri, timeout_s=timeout_s),
                                    count_fn=(lambda: core.count) if core is not None else None,
                                    margin_ticks=margin_ticks, backoff_s=backoff_s, backoff_max_s=backoff_max_s)
        except BaseException:
            self.close()
            raise

    @property
    def core(self) -> Any:
        return self.simulator.core if self.simulator is not None else None

    def drive(self, tick: float, rate: float = 0.0) -> None:
        """The belt's encoder is at ``tick``: the link's deadlines use it, and the simulator's counter follows it.

        Against a real PLC only the link's count moves (the PLC has its own encoder).
        """
        if self.simulator is not None:         # the PLC's encoder first: the vision side never reads ahead of it
            self.simulator.core.drive(tick, rate)
        if self.isolated and self.link is not None:
            self.link.set_count(int(tick))

    def close(self) -> None:
        """Close the link (sending what is queued first) and stop the simulator (ending their processes)."""
        try:
            if self.link is not None:
                self.link.close()
        finally:
            if self.simulator is not None:
                getattr(self.simulator, "close", self.simulator.stop)()


def _region_jet(line: Any, cmd: Any, reason: str, margin: int = 0) -> Any:
    """The dump gate over a failed command's ticks (widened by ``margin``): every nozzle, nominal latency."""
    from foodvision.sim.walnut_line import Jet
    from foodvision.sorter.ejector import FireCommand

    c = line.config
    bank = c.nozzle_bank()
    t0, t1 = cmd.open_tick - margin, cmd.close_tick + margin
    on = float(line.tick_at_time(line.time_of_tick(t0) + c.valve_latency_s))
    off = float(line.tick_at_time(line.time_of_tick(t1) + c.valve_latency_s))
    fc = FireCommand(-1, 0, bank.n_nozzles - 1, t0, t1, cmd.issued_tick, f"fail_safe: {reason}")
    return Jet(fc, on, off, bank.nozzle_span(0)[0], bank.nozzle_span(bank.n_nozzles - 1)[1], True)


class WalnutPlcActuator:
    """The simulated line's valves driven through the PLC (see the module docstring).

    Parameters
    ----------
    session : PlcSession
        With ``simulate=True`` (the accounting reads what the simulator actuated).
    line : SimulatedLine
    audit : AuditLog, optional
        The sorter's audit log; each command's outcome is appended to it.
    sync_timeout_s : float
        Longest wait per block for the link to settle the commands whose
        deadline the belt is about to pass.
    fallback : {"dump_gate", "none"}
        Fail-safe for an air jet that cannot reach the PLC in time: the dump
        gate diverts the whole belt over the jet's ticks (widened by
        ``dump_gate_margin_ticks``); ``"none"`` only counts it (to measure what
        the fallback saves).
    dump_gate_margin_ticks : int
    """

    def __init__(self, session: PlcSession, line: Any, *, audit: Any = None, sync_timeout_s: float = 2.0,
                 fallback: str = "dump_gate", dump_gate_margin_ticks: int = 0) -> None:
        if session.core is None:
            raise ValueError("WalnutPlcActuator needs a PlcSession with simulate=True: the accounting of the "
                             "simulated belt reads what the PLC simulator actuated")
        if fallback not in ("dump_gate", "none"):
            raise ValueError(f"fallback must be 'dump_gate' or 'none', got {fallback!r}")
        if int(dump_gate_margin_ticks) < 0:
            raise ValueError(f"dump_gate_margin_ticks must be >= 0, got {dump_gate_margin_ticks!r}")
        self.dump_gate_margin_ticks = int(dump_gate_margin_ticks)
        self.session, self.line, self.audit = session, line, audit
        self.link = session.link
        self.sync_timeout_s = float(sync_timeout_s)
        self.fallback = fallback
        self._cmd: dict[int, Any] = {}
        self._buffer: list[Any] = []
        self.fallback_jets = 0
        self.failed = 0
        self.submitted = 0
        self.actuated = 0
        self.audit_records = 0
        #: the accounting must wait this much longer: jets now come when the PLC actuates them
        self.extra_carry_ticks = line.config.nozzle_distance_ticks + 2 * line.config.block_lines

    def _belt(self, cmds: list[Any]) -> int:
        t = float(self.line.imaged_ticks)
        for c in cmds:
            t = max(t, float(c.issued_tick))
        return int(t)

    def execute(self, cmds: list[Any]) -> list[Any]:
        """Send one block's fire commands through the PLC; return the jets actuated (and fallbacks) so far.

        Pipelined lockstep: before the belt moves to the block's tick, the link
        must have settled every command whose deadline (action count minus the
        margin) that tick passes; commands further ahead stay in flight.
        """
        tick = self._belt(cmds)
        self.link.wait_due(tick, self.sync_timeout_s)
        self.session.drive(tick)          # stepped: the simulated belt, not wall time, moves the encoder
        for c in cmds:
            a = AirJet(self.link.new_id(), int(c.nozzle0), int(c.nozzle1), max(int(c.open_tick), 0),
                       max(int(c.close_tick), max(int(c.open_tick), 0)), int(c.fragment_id),
                       str(c.reason).split(":")[0])
            self._cmd[a.action_id] = c
            self.submitted += 1
            self.link.submit(a)
        if cmds:
            self.link.wait_due(tick, self.sync_timeout_s)    # the block's own late ones fail at once
        core = self.session.core
        driven = getattr(core, "take_actuated_driven", core.take_actuated)()
        self._buffer.extend(driven)
        if driven:
            # the PLC executed actions at this count: the link must know it was alive then (if it restarts
            # later, only what it had armed beyond this count is unknown and handled fail-safe)
            self.link.confirm(tick, self.sync_timeout_s)
        return self._collect(tick)

    def _collect(self, tick: float) -> list[Any]:
        core = self.session.core
        # a simulator process reports the actuations with the drives (no extra round trip)
        self._buffer.extend(getattr(core, "take_actuated_driven", core.take_actuated)())
        due = sorted((r for r in self._buffer if r.action_count <= tick), key=lambda r: (r.action_count,
                                                                                         r.action.action_id))
        self._buffer = [r for r in self._buffer if r.action_count > tick]
        jets = []
        for r in due:
            c = self._cmd.pop(r.action.action_id, None)
            if c is None or not isinstance(r.action, AirJet):
                continue
            cmd = dataclasses.replace(c, issued_tick=float(r.arrival_count))
            jets.extend(self.line.execute([cmd]))
            self.actuated += 1
        for a, why in sorted(self.link.take_failed(), key=lambda f: (f[0].action_count, f[0].action_id)):
            c = self._cmd.pop(a.action_id, None)
            if c is None:
                continue
            self.failed += 1
            if self.fallback == "dump_gate":
                jets.append(_region_jet(self.line, c, why, self.dump_gate_margin_ticks))
                self.fallback_jets += 1
        recs = self.link.take_records()
        if recs and self.audit is not None:
            self.audit.extend(recs)
            self.audit_records += len(recs)
        return jets

    def finish(self) -> list[Any]:
        """The belt runs on until every command sent has been actuated or handled fail-safe."""
        self.link.flush(max(self.sync_timeout_s, 5.0))
        end = max([c.close_tick for c in self._cmd.values()], default=self.line.imaged_ticks) + 1
        self.session.drive(end, 0.0)
        self.link.settle(self.link.backoff_max_s * 2 + max(self.sync_timeout_s, 5.0))
        self._buffer.extend(self.session.core.take_actuated())       # everything, whenever it was actuated
        return self._collect(end)

    def summary(self) -> dict[str, Any]:
        s = self.link.summary()
        core = self.session.core
        s.update(uri=self.session.uri, submitted=self.submitted, actuated=self.actuated, fallback=self.fallback,
                 fallback_region_rejects=self.fallback_jets, not_actuated=self.failed,
                 audit_records=self.audit_records,
                 plc_epoch=core.epoch, unaccounted=len(self._cmd))
        return s


class PoultryPlcObserver(LineObserver):
    """Product rejects of the poultry inspector to the PLC (see the module docstring).

    Parameters
    ----------
    session : PlcSession
    gate_distance_ticks : int
        X-ray line to reject gate, encoder ticks (2500 = 1 m at 0.4 mm).
    audit_path : path-like, optional
        Hash-chained log of every command and what the PLC acknowledged
        (opened at the run's start).
    ticks_per_s : float
        Rate at which the simulator's encoder runs on between two drives,
        ticks per second (0: it steps with the products' ticks).
    sync_timeout_s : float
    """

    def __init__(self, session: PlcSession, *, gate_distance_ticks: int = 2500, audit_path: Any = None,
                 ticks_per_s: float = 0.0, sync_timeout_s: float = 2.0) -> None:
        if int(gate_distance_ticks) < 0:
            raise ValueError(f"gate_distance_ticks must be >= 0, got {gate_distance_ticks!r}")
        self.session, self.link = session, session.link
        self.gate = int(gate_distance_ticks)
        self.audit_path = audit_path
        self.ticks_per_s = float(ticks_per_s)
        self.sync_timeout_s = float(sync_timeout_s)
        self._audit: Any = None
        self._tick = 0
        self._sent: dict[int, int] = {}
        self.stopped: list[dict[str, Any]] = []
        self.rejected_by_plc: list[int] = []
        self.audit_records = 0

    @property
    def tick(self) -> int:
        """The last encoder tick inspected."""
        return self._tick

    def run_start(self, meta: dict[str, Any]) -> None:
        if self.audit_path is not None:
            from pathlib import Path

            from foodvision.io.audit import AuditLog

            p = Path(self.audit_path)
            if p.exists():
                p.unlink()          # the run's folder was cleared by the inspection (--force)
            self._audit = AuditLog(p, fsync=False)

    def decisions(self, records: Any) -> None:
        for p in records:
            self._tick = max(self._tick, int(p["ticks"][1]))
        self.session.drive(self._tick, self.ticks_per_s)

    def commands(self, commands: Any) -> None:
        for c in commands:
            t0, t1 = int(c["ticks"][0]) + self.gate, int(c["ticks"][1]) + self.gate
            reasons = c.get("reasons") or ["contaminant"]
            a = ProductReject(self.link.new_id(), int(c["product"]), t0, t1, str(reasons[0]))
            self._sent[a.action_id] = int(c["product"])
            self.link.submit(a)
        self.link.flush(self.sync_timeout_s)

    def status(self, state: dict[str, Any]) -> None:
        self._collect()

    def _collect(self) -> None:
        core = self.session.core
        if core is not None:
            for r in core.take_actuated():
                if isinstance(r.action, ProductReject):
                    self.rejected_by_plc.append(r.action.product_id)
        for a, why in self.link.take_failed():
            if isinstance(a, ProductReject):
                self.stopped.append({"product": a.product_id, "reason": why, "ticks": [a.tick0, a.tick1]})
        recs = self.link.take_records()
        if recs and self._audit is not None:
            self._audit.extend(recs)
            self.audit_records += len(recs)

    def run_end(self, summary: dict[str, Any]) -> None:
        self.finish()

    def finish(self) -> None:
        """The belt runs on past the last reject; collect; close the audit log."""
        self.link.flush(max(self.sync_timeout_s, 5.0))
        end = self._tick + self.gate + 10_000
        self._tick = end                      # the belt runs on: what is still queued either goes or expires
        self.session.drive(end, 0.0)
        self.link.settle(self.link.backoff_max_s * 2 + max(self.sync_timeout_s, 5.0))
        self._collect()
        if self._audit is not None:
            self._audit.close()
            self._audit = None

    def summary(self) -> dict[str, Any]:
        s = self.link.summary()
        s.update(uri=self.session.uri, products_rejected_by_plc=len(set(self.rejected_by_plc)),
                 products_stopped=len(self.stopped), stopped=self.stopped[:50], audit_records=self.audit_records,
                 audit_log=None if self.audit_path is None else str(self.audit_path),
                 gate_distance_ticks=self.gate)
        return s


@contextlib.contextmanager
def plc_actuator(uri: str | None, audit: Any = None, console: Any = None) -> Iterator[Any]:
    """``actuator`` for :func:`~foodvision.sorter.simulate.simulate_sort` from ``walnut sort --simulate --plc URI``.

    Yields None without a URI; otherwise serves a PLC simulator at ``uri`` (the
    line is simulated), links to it and closes both at the end.
    """
    if uri is None:
        yield None
        return
    try:
        session = PlcSession(uri, simulate=True)
    except ImportError as exc:
        from foodvision.plc.cli import missing_extra

        raise missing_extra(exc) from None
    if console is not None:
        console.print(f"PLC simulator at {session.uri} ({session.link.protocol})")
    try:
        yield lambda line: WalnutPlcActuator(session, line, audit=audit)
    finally:
        session.close()


@contextlib.contextmanager
def plc_observer(uri: str | None, simulate: bool, recording: Any, out: Any, belt_speed_m_s: float,
                 pitch_mm: float = 0.4) -> Iterator[Any]:
    """The :class:`PoultryPlcObserver` of ``rig inspect --plc URI [--simulate]`` (None without a URI).

    Its audit log is ``plc_audit.jsonl`` in the inspection's output folder.
    """
    from pathlib import Path

    if uri is None:
        if simulate:
            import click

            raise click.UsageError("--simulate needs --plc URI: it serves the PLC simulator at that address")
        yield None
        return
    try:
        session = PlcSession(uri, simulate=simulate)
    except ImportError as exc:
        from foodvision.plc.cli import missing_extra

        raise missing_extra(exc) from None
    rec = Path(recording)
    folder = Path(out) if out is not None else rec.with_name(rec.name + "-inspection")
    # the encoder steps with the recording's ticks (the replay is not paced to the belt)
    obs = PoultryPlcObserver(session, audit_path=folder / "plc_audit.jsonl")
    if session.simulator is None and not session.isolated:
        session.link.count_fn = lambda: obs.tick     # the vision side's encoder: the ticks it has inspected
    try:
        yield obs
    finally:
        session.close()
