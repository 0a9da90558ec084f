"""The PLC simulator and the output link in child processes, off the sorter's interpreter.

A real PLC is another machine, and the link's network stack (``pymodbus``,
``asyncua``) is Python code: run as threads in the sorter's process, the
simulator's server, its scan cycle and the link's sender compete with the
sorter for the interpreter lock.  Here each runs in a child process of its
own (``multiprocessing`` *spawn*), driven over a pipe:

* :class:`SimulatorProcess` serves a :class:`~foodvision.plc.simulator.PlcSimulator`
  (the real protocol server) in a child; the simulated belt drives its encoder
  through the pipe (a side channel of the simulator process, as a shared
  encoder input would), and :attr:`SimulatorProcess.core` reads back what it
  actuated (:class:`RemoteCore`, the interface of
  :class:`~foodvision.plc.simulator.PlcCore`).
* :class:`LinkProcess` runs a :class:`~foodvision.plc.link.PlcLink` in a
  child: actions go down the pipe without waiting; every request's answer
  carries back the acknowledgements' audit records, the actions failed safe
  and the counters, for the owner's accounting.  The vision side's encoder is
  the count the owner last gave (:meth:`LinkProcess.set_count`).

The owner uses no thread: it blocks on the pipe only when it waits.  A child
always ends: on :meth:`close` (exit, then terminate, then kill, each bounded),
when the owner exits (daemon processes), and when the owner dies (the child's
pipe reaches its end, and a watchdog ends it when its parent process changes).
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

__all__ = ["SimulatorProcess", "RemoteCore", "LinkProcess"]

#: longest wait for a child to start serving (spawning imports the protocol stack)
START_TIMEOUT_S = 120.0


# ---------------------------------------------------------------------- child side
def _watch_parent(ppid: int) -> None:
    """In the child: end the process when the parent is gone (re-parented), even if the main thread is stuck."""
    while True:
        time.sleep(0.25)
        if os.getppid() != ppid:
            os._exit(3)


def _child_setup(ppid: int) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C reaches the process group: the owner ends the child
    threading.Thread(target=_watch_parent, args=(ppid,), name="parent-watch", daemon=True).start()


def _serve_requests(conn: Any, handle: Any) -> None:
    """Answer ``(op, *args)`` requests until ``exit`` or the end of the pipe; one-way ops start with ``!``."""
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        op, args = msg[0], msg[1:]
        if op == "exit":
            return
        try:
            out = ("ok", handle(op, args))
        except Exception as exc:  # noqa: BLE001 - reported to the owner
            out = ("err", f"{type(exc).__name__}: {exc}")
        if not op.startswith("!"):
            try:
                conn.send(out)
            except (BrokenPipeError, OSError):
                return


def _simulator_main(conn: Any, ppid: int, protocol: str, host: str, port: int, core_kw: dict, sim_kw: dict) -> None:
    _child_setup(ppid)
    from foodvision.plc.simulator import PlcCore, PlcSimulator

    core = PlcCore(**core_kw)
    sim = PlcSimulator(protocol, host, port, core=core, **sim_kw)
    try:
        sim.start()
    except Exception as exc:  # noqa: BLE001 - reported to the owner
        conn.send(("err", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ok", sim.port))

    def handle(op: str, args: tuple) -> Any:
        if op == "drive":                      # the belt's count; answers what has been actuated since
            c = core.drive(*args)
            return c, core.take_actuated()
        if op == "sim":                        # start / stop serving (a PLC restart)
            getattr(sim, args[0])()
            return sim.running
        if op == "cpu":
            return time.process_time()
        if op == "snapshot":
            with core._lock:
                return _snapshot(core, sim)
        v = getattr(core, op)
        return v(*args) if callable(v) else v

    try:
        _serve_requests(conn, handle)
    finally:
        sim.stop()


def _snapshot(core: Any, sim: Any) -> dict[str, Any]:
    return {"count": core.count, "epoch": core.epoch, "arrivals": list(core.arrivals),
            "actuated": list(core.actuated), "statuses": list(core.statuses),
            "lost_at_reboot": list(core.lost_at_reboot), "pending": core.pending, "halted": core.halted,
            "min_margin_ticks": core.min_margin_ticks, "running": sim.running}


def _link_main(conn: Any, ppid: int, uri: str, transport_kw: dict, link_kw: dict) -> None:
    _child_setup(ppid)
    from foodvision.plc.link import PlcLink, connect_transport

    encoder = [0]
    try:
        link = PlcLink(connect_transport(uri, **transport_kw), count_fn=lambda: encoder[0], **link_kw)
    except Exception as exc:  # noqa: BLE001 - reported to the owner
        conn.send(("err", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ok", link.protocol))

    def state() -> dict[str, Any]:
        with link._lock:
            recs, link._records = link._records, []
            failed, link._failed = link._failed, []
            owed = dict(link._owed)
        return {"records": recs, "failed": failed, "owed": owed, "stats": dict(link.stats), "connected": link.connected,
                "line_status": dict(link.line_status), "last_error": link.last_error}

    def handle(op: str, args: tuple) -> Any:
        if op == "cpu":
            return time.process_time()
        if op == "!count":
            encoder[0] = int(args[0])
            return None
        if op == "!submit":
            for action, t in args[0]:
                link.submit(action, t)
            return None
        if op in ("wait_due", "flush", "settle", "confirm"):
            return getattr(link, op)(*args), state()
        if op == "summary":
            return link.summary(), state()
        if op == "close":
            link.close(*args)
            return link.summary(), state()
        raise ValueError(f"unknown request {op!r}")

    try:
        _serve_requests(conn, handle)
    finally:
        if not link.closing:
            link.close(2.0)


# ---------------------------------------------------------------------- owner side
_MAIN_LOCK = threading.Lock()


def _start_without_main(process: Any) -> None:
    """Start a *spawn* process without re-running the owner's ``__main__`` in it.

    The child needs only this package; a script that makes a session at
    its top level (without an ``if __name__ == "__main__":`` guard) would
    otherwise be run again by the child, which multiprocessing refuses.
    """
    import sys
    import types

    with _MAIN_LOCK:
        main = sys.modules.get("__main__")
        sys.modules["__main__"] = types.ModuleType("__main__")     # no __file__, no __spec__: nothing to re-run
        try:
            process.start()
        finally:
            if main is not None:
                sys.modules["__main__"] = main


class _Child:
    """One child process and its request pipe (owner side)."""

    def __init__(self, target: Any, args: tuple, name: str, timeout: float = START_TIMEOUT_S) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")          # never fork a process that runs threads
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=target, args=(child, os.getpid(), *args), name=name, daemon=True)
        _start_without_main(self.process)
        child.close()
        self._lock = threading.Lock()
        self.name = name
        try:
            self.hello = self._answer(timeout)
        except BaseException:
            self.end()
            raise

    @property
    def pid(self) -> int | None:
        return self.process.pid

    @property
    def alive(self) -> bool:
        return self.process.is_alive()

    def _answer(self, timeout: float) -> Any:
        try:
            ready = self._conn.poll(timeout)
            msg = self._conn.recv() if ready else None
        except (EOFError, OSError):
            msg = None
        if msg is None:
            raise ConnectionError(f"{self.name} (pid {self.pid}) did not answer within {timeout:g} s"
                                  if self.alive else f"{self.name} ended (exit code {self.process.exitcode})")
        if msg[0] == "err":
            raise RuntimeError(f"{self.name}: {msg[1]}")
        return msg[1]

    def call(self, op: str, *args: Any, timeout: float = 60.0) -> Any:
        with self._lock:
            try:
                self._conn.send((op, *args))
            except (BrokenPipeError, OSError) as exc:
                raise ConnectionError(f"{self.name} ended: {exc}") from exc
            return self._answer(timeout)

    def tell(self, op: str, *args: Any) -> None:
        """A one-way request (``op`` starts with ``!``)."""
        with self._lock:
            try:
                self._conn.send((op, *args))
            except (BrokenPipeError, OSError) as exc:
                raise ConnectionError(f"{self.name} ended: {exc}") from exc

    def end(self, timeout: float = 10.0) -> None:
        """Ask the child to exit; terminate, then kill it if it does not (each wait bounded)."""
        with self._lock:
            try:
                self._conn.send(("exit",))
            except (BrokenPipeError, OSError):
                pass
        p = self.process
        p.join(timeout)
        if p.is_alive():
            p.terminate()
            p.join(5)
        if p.is_alive():
            p.kill()
            p.join(5)
        self._conn.close()


class RemoteCore:
    """The interface of :class:`~foodvision.plc.simulator.PlcCore` for a core served by a :class:`SimulatorProcess`.

    After the process has ended, the values are those of its last snapshot.
    """

    def __init__(self, owner: SimulatorProcess) -> None:
        self._owner = owner
        self._actuated_buffer: list[Any] = []

    def _get(self, name: str, *args: Any) -> Any:
        child = self._owner._child
        if child is None:
            snap = self._owner._final
            if snap is None or name not in snap:
                raise RuntimeError(f"the PLC simulator process has ended: PlcCore.{name} is not available")
            return snap[name]
        return child.call(name, *args)

    count = property(lambda self: self._get("count"), doc="Current encoder count.")
    epoch = property(lambda self: self._get("epoch"), doc="Epoch (increments at every PLC start).")
    arrivals = property(lambda self: self._get("arrivals"), doc="Every action as it reached the PLC.")
    actuated = property(lambda self: self._get("actuated"), doc="Every action the PLC executed.")
    statuses = property(lambda self: self._get("statuses"), doc="Line statuses received.")
    lost_at_reboot = property(lambda self: self._get("lost_at_reboot"))
    pending = property(lambda self: self._get("pending"), doc="Armed actions not yet executed.")
    halted = property(lambda self: self._get("halted"))
    min_margin_ticks = property(lambda self: self._get("min_margin_ticks"))

    def drive(self, tick: float, rate: float = 0.0) -> int:
        """Set the encoder to the belt's count (one round trip); the actuations it caused are kept for
        :meth:`take_actuated`."""
        c, acts = self._owner._alive().call("drive", float(tick), float(rate))
        self._actuated_buffer.extend(acts)
        return c

    def take_actuated(self) -> list[Any]:
        """Actuations since the previous call: those reported with the drives, then any newer."""
        out, self._actuated_buffer = self._actuated_buffer, []
        if self._owner._child is not None:
            out.extend(self._owner._child.call("take_actuated"))
        return out

    def take_actuated_driven(self) -> list[Any]:
        """Actuations reported with the drives since the previous call (no round trip)."""
        out, self._actuated_buffer = self._actuated_buffer, []
        return out

    def scan(self) -> None:
        self._owner._alive().call("scan")

    def submit(self, words: list[int]) -> tuple[int, int, int]:
        return self._owner._alive().call("submit", list(words))

    def halt(self) -> None:
        self._owner._alive().call("halt")

    def boot(self) -> None:
        self._owner._alive().call("boot")

    def reboot(self) -> None:
        self._owner._alive().call("reboot")

    def actuated_jets(self) -> list[Any]:
        from foodvision.plc.actions import AirJet

        return [r.action for r in self.actuated if isinstance(r.action, AirJet)]

    def actuated_rejects(self) -> list[Any]:
        from foodvision.plc.actions import ProductReject

        return [r.action for r in self.actuated if isinstance(r.action, ProductReject)]


class SimulatorProcess:
    """A PLC simulator (:class:`~foodvision.plc.simulator.PlcSimulator`) served by a child process.

    Same interface as ``PlcSimulator``: :meth:`start` serves (the first call
    starts the process), :meth:`stop` stops serving (the PLC halts and loses
    what it had armed; :meth:`start` again reboots it, new epoch), and
    :attr:`core` reads the PLC's program.  :meth:`close` ends the process.

    Parameters
    ----------
    protocol : {"opcua", "modbus"}
    host : str
        Interface to bind (loopback by default).
    port : int
        TCP port; 0 picks a free one.
    min_margin_ticks, line_rate : see :class:`~foodvision.plc.simulator.PlcCore`.
    scan_period_s : float
        The simulator's scan cycle.
    """

    def __init__(self, protocol: str, host: str = "127.0.0.1", port: int = 0, *, min_margin_ticks: int = 0,
                 line_rate: float = 0.0, scan_period_s: float = 0.002) -> None:
        if protocol not in ("opcua", "modbus"):
            raise ValueError(f"protocol must be 'opcua' or 'modbus', got {protocol!r}")
        from foodvision.plc.simulator import PlcCore, free_port

        PlcCore(min_margin_ticks=min_margin_ticks, line_rate=line_rate)      # validates here, in the owner
        self.protocol, self.host = protocol, str(host)
        self.port = int(port) or free_port(self.host)
        self._core_kw = {"min_margin_ticks": int(min_margin_ticks), "line_rate": float(line_rate)}
        self._sim_kw = {"scan_period_s": float(scan_period_s)}
        self._child: _Child | None = None
        self._final: dict[str, Any] | None = None
        self._serving = False
        self.core = RemoteCore(self)
        self.starts = 0

    @property
    def uri(self) -> str:
        from foodvision.plc.link import plc_uri

        return plc_uri(self.protocol, self.host, self.port)

    @property
    def pid(self) -> int | None:
        """The child process's id (None before :meth:`start`)."""
        return None if self._child is None else self._child.pid

    @property
    def running(self) -> bool:
        return self._child is not None and self._serving

    def cpu_seconds(self) -> float:
        """CPU time of the simulator's process so far (all its threads), s."""
        return float(self._alive().call("cpu"))

    def _alive(self) -> _Child:
        if self._child is None:
            raise RuntimeError("the PLC simulator process is not running: start() it")
        return self._child

    def start(self, timeout: float = START_TIMEOUT_S) -> SimulatorProcess:
        """Serve (starting the process at the first call; a restart after :meth:`stop` reboots the PLC)."""
        from foodvision.plc.stack import require_stack

        if self._child is None:
            require_stack(self.protocol)
            self._child = _Child(_simulator_main, (self.protocol, self.host, self.port, self._core_kw,
                                                   self._sim_kw), f"plc-sim-{self.protocol}", timeout)
            self._final = None
        elif not self._serving:
            self._child.call("sim", "start", timeout=timeout)
        self._serving = True
        self.starts += 1
        return self

    def stop(self) -> None:
        """Stop serving; open connections are closed; the PLC halts (its armed actions are lost)."""
        if self._child is not None and self._serving:
            self._child.call("sim", "stop")
            self._serving = False

    def close(self, timeout: float = 10.0) -> None:
        """Stop serving and end the process; :attr:`core` keeps the last snapshot."""
        child, self._child = self._child, None
        if child is None:
            return
        try:
            self._final = child.call("snapshot", timeout=timeout)
        except (ConnectionError, RuntimeError):
            pass
        finally:
            self._serving = False
            child.end(timeout)

    def __enter__(self) -> SimulatorProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


class LinkProcess:
    """A :class:`~foodvision.plc.link.PlcLink` run by a child process (same interface for its owner).

    Parameters
    ----------
    uri : str
        ``opc.tcp://HOST:PORT`` or ``modbus+tcp://HOST:PORT``.
    timeout_s : float
        Per-request timeout of the transport.
    margin_ticks, queue_size, backoff_s, backoff_max_s, max_records :
        As :class:`~foodvision.plc.link.PlcLink`.
    id_base : int, optional
        High 31 bits of the owner's action ids (random by default); the
        child's own ids (line statuses) use the next base.

    Notes
    -----
    :meth:`submit` sends down the pipe and returns.  The waits
    (:meth:`wait_due`, :meth:`flush`, :meth:`settle`) are round trips whose
    answers bring back the records, the failed actions and the counters;
    :meth:`take_records` and :meth:`take_failed` return what has come back.
    """

    def __init__(self, uri: str, *, timeout_s: float = 1.0, margin_ticks: int = 0, queue_size: int = 4096,
                 backoff_s: float = 0.05, backoff_max_s: float = 1.0, max_records: int = 100_000,
                 id_base: int | None = None) -> None:
        from foodvision.plc.link import PlcLink, parse_plc_uri
        from foodvision.plc.stack import require_stack

        proto, _, _ = parse_plc_uri(uri)
        require_stack(proto)
        if id_base is None:
            import secrets

            id_base = secrets.randbelow((1 << 31) - 1)
        if not 0 <= int(id_base) < (1 << 31) - 1:
            raise ValueError(f"id_base must be in [0, 2**31 - 1), got {id_base!r}")
        link_kw = {"margin_ticks": int(margin_ticks), "queue_size": int(queue_size), "backoff_s": float(backoff_s),
                   "backoff_max_s": float(backoff_max_s), "max_records": int(max_records),
                   "id_base": int(id_base) + 1}
        PlcLink.check_options(**link_kw)
        self.protocol = proto
        self.margin_ticks = int(margin_ticks)
        self.backoff_s, self.backoff_max_s = float(backoff_s), float(backoff_max_s)
        self.max_records = int(max_records)
        self._next_id = int(id_base) << 32
        self.submit_times: dict[int, float] = {}
        self._records: list[dict[str, Any]] = []
        self._failed: list[tuple[Any, str]] = []
        self.stats: dict[str, int] = dict.fromkeys(("sent", "acknowledged", "late", "lost", "failed_safe", "reconnects",
                                                    "duplicates", "resent", "send_errors", "plc_restarts"), 0)
        self.connected = False
        self.line_status = {"state": "running", "reason": ""}
        self.last_error = ""
        self._summary: dict[str, Any] | None = None
        self._pending: list[tuple[Any, float]] = []
        self._owed: dict[int, int] = {}        # id -> action count not known to be settled (as of the last answer)
        self._actions: dict[int, Any] = {}     # submitted actions not long past (to fail them if the child dies)
        self._count = 0
        self._child: _Child | None = _Child(_link_main, (uri, {"timeout_s": float(timeout_s)}, link_kw),
                                            f"plc-link-{proto}")

    @property
    def pid(self) -> int | None:
        return None if self._child is None else self._child.pid

    def cpu_seconds(self) -> float:
        """CPU time of the link's process so far (all its threads), s (nan once it has ended)."""
        out = self._call("cpu")
        return float("nan") if out is None else float(out)

    def new_id(self) -> int:
        """A new idempotent action id (re-sends reuse it)."""
        self._next_id += 1
        return self._next_id

    def set_count(self, tick: int) -> None:
        """The vision side's encoder count (the belt's), for the link's deadlines."""
        self._count = int(tick)
        if len(self._actions) > 4096:
            self._actions = {i: a for i, a in self._actions.items()
                             if i in self._owed or a.end_count >= self._count - 100_000}
        self._send_pending()
        self._tell("!count", int(tick))

    def submit(self, action: Any) -> bool:
        """Hand one action to the link (never blocks; sent down the pipe with the next request).

        False when the link's process has ended (the action is handled fail-safe, ``lost``).
        """
        t = time.perf_counter()
        if len(self.submit_times) < self.max_records:
            self.submit_times[action.action_id] = t
        self._actions[action.action_id] = action
        self._owed[action.action_id] = action.action_count
        if self._child is None:
            self._fail_owed()
            return False
        self._pending.append((action, t))
        return True

    def _send_pending(self) -> None:
        if self._pending and self._child is not None:
            batch, self._pending = self._pending, []
            self._tell("!submit", batch)

    def _tell(self, op: str, *args: Any) -> None:
        if self._child is not None:
            try:
                self._child.tell(op, *args)
            except ConnectionError as exc:
                self._child_lost(exc)

    def _call(self, op: str, *args: Any, timeout: float = 60.0) -> Any:
        """A round trip; None when the child has ended (then everything owed is failed safe)."""
        if self._child is None:
            return None
        try:
            return self._child.call(op, *args, timeout=timeout)
        except ConnectionError as exc:
            self._child_lost(exc)
            return None

    def _child_lost(self, exc: BaseException) -> None:
        """The link's process ended unexpectedly: what it owed is lost, handled fail-safe; the line says why."""
        child, self._child = self._child, None
        if child is not None:
            child.end(2.0)
        self.last_error = f"the PLC link process ended: {exc}"
        self.connected = False
        self._pending = []
        self._fail_owed()
        if self._summary is None:
            self._summary = {"protocol": self.protocol, **{k: self.stats[k] for k in (
                "sent", "acknowledged", "late", "failed_safe", "reconnects", "lost", "duplicates", "resent",
                "plc_restarts", "send_errors")}, "latency_ms_p50": None, "latency_ms_p99": None,
                "margin_ticks_p01": None, "margin_ticks_min": None, "line_status": dict(self.line_status),
                "status_changes": [dict(self.line_status, count=self._count)], "last_error": self.last_error}

    def _fail_owed(self) -> None:
        for aid in list(self._owed):
            del self._owed[aid]
            a = self._actions.pop(aid, None)
            if a is None:
                continue
            self._failed.append((a, "lost"))
            self._records.append({"type": "plc_command", "protocol": self.protocol, "action": a.to_dict(),
                                  "status": "not_executed", "arrival_count": None, "epoch": None,
                                  "failed_safe": "lost"})
            self.stats["failed_safe"] += 1
            self.stats["lost"] += 1
        self.line_status = {"state": "fail_safe", "reason": "lost"}
        if self._summary is not None:
            self._summary.update({k: self.stats[k] for k in ("failed_safe", "lost")},
                                 line_status=dict(self.line_status), last_error=self.last_error)

    def _update(self, st: dict[str, Any]) -> None:
        self._owed = st["owed"]
        self._records.extend(st["records"])
        self._failed.extend(st["failed"])
        self.stats, self.connected = st["stats"], st["connected"]
        self.line_status, self.last_error = st["line_status"], st["last_error"]

    def _wait(self, op: str, *args: Any, timeout: float) -> bool:
        self._send_pending()
        out = self._call(op, *args, float(timeout), timeout=float(timeout) + 30.0)
        if out is None:
            return False
        ok, st = out
        self._update(st)
        return bool(ok)

    def wait_due(self, tick: int, timeout: float = 5.0) -> bool:
        """See :meth:`PlcLink.wait_due <foodvision.plc.link.PlcLink.wait_due>`.

        No round trip when no action not yet known to be settled is due at
        ``tick`` (what the owner knows: its submissions, and what the link
        owed at its last answer).
        """
        lim = int(tick) + self.margin_ticks
        if not any(c <= lim for c in self._owed.values()):
            self._send_pending()
            return True
        return self._wait("wait_due", int(tick), timeout=timeout)

    def confirm(self, count: int, timeout: float = 5.0) -> bool:
        """See :meth:`PlcLink.confirm <foodvision.plc.link.PlcLink.confirm>` (one round trip)."""
        return self._wait("confirm", int(count), timeout=timeout)

    def flush(self, timeout: float = 5.0) -> bool:
        """See :meth:`PlcLink.flush <foodvision.plc.link.PlcLink.flush>`."""
        return self._wait("flush", timeout=timeout)

    def settle(self, timeout: float = 5.0) -> bool:
        """See :meth:`PlcLink.settle <foodvision.plc.link.PlcLink.settle>`."""
        return self._wait("settle", timeout=timeout)

    def take_records(self) -> list[dict[str, Any]]:
        """Audit records come back since the previous call."""
        out, self._records = self._records, []
        return out

    def take_failed(self) -> list[tuple[Any, str]]:
        """Actions failed safe come back since the previous call, with the reason."""
        out, self._failed = self._failed, []
        return out

    def summary(self) -> dict[str, Any]:
        """The ``plc`` block of a run's ``--json`` (the last one once the link is closed)."""
        self._send_pending()
        out = self._call("summary")
        if out is None:
            return dict(self._summary or {})
        s, st = out
        self._update(st)
        return s

    def close(self, timeout: float = 10.0) -> None:
        """Send what is queued (within ``timeout``), close the link and end the process."""
        self._send_pending()
        out = self._call("close", float(timeout), timeout=float(timeout) * 2 + 30.0)
        child, self._child = self._child, None
        if out is not None:
            self._summary, st = out
            self._update(st)
        if child is not None:
            child.end()
