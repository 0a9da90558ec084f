"""The PLC simulator: a real OPC UA or Modbus TCP server holding an encoder and executing line actions.

:class:`PlcCore` is the PLC's program: an encoder counter, a table of armed
actions, the set of action ids already seen (idempotence), and the records of
what arrived (arrival count) and what it actuated (action count).  It
executes an armed action when its counter reaches the action's count.  A
PLC that stops (:meth:`PlcCore.halt`) executes nothing more and loses its
armed table and the seen ids, as a PLC without retained memory does; when it
boots again (:meth:`PlcCore.boot`) the ``epoch`` it reports in every
acknowledgement has incremented, so the vision side knows to re-send what it
had armed.

The counter follows the simulated belt: the twin calls :meth:`PlcCore.drive`
with the belt's encoder count (and optionally a rate, ticks per second, at
which the counter then runs on between two drives, never backwards); a
standalone simulator (``foodvision plc simulate --line-rate``) runs free.

:class:`PlcSimulator` serves one core over OPC UA (``asyncua``) or Modbus TCP
(``pymodbus``) on a host and port, in a thread of its own; ``stop`` and
``start`` again restart the PLC (same port, new epoch).  Address space and
register layout: :mod:`foodvision.plc.opcua`, :mod:`foodvision.plc.modbus`
and ``docs/plc.md``.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

from foodvision.plc._serving import ServerThread
from foodvision.plc.actions import (
    ARMED,
    DUPLICATE,
    FRAME_WORDS,
    INVALID,
    LATE,
    STATUS_NAMES,
    AirJet,
    LineStatus,
    ProductReject,
    decode,
)
from foodvision.plc.link import plc_uri

__all__ = ["PlcCore", "PlcSimulator", "ArrivalRecord", "ActuationRecord", "free_port",
           "ARMED", "DUPLICATE", "LATE", "INVALID", "STATUS_NAMES"]

#: acknowledgement statuses (wire values)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (bind to port 0 and read it back)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass
class ArrivalRecord:
    """One action as it reached the PLC."""

    action_id: int
    kind: int
    action_count: int
    arrival_count: int
    status: str
    epoch: int
    wall_s: float


@dataclass
class ActuationRecord:
    """One action the PLC executed: what it actuated and at which count."""

    action: Any
    arrival_count: int
    action_count: int
    scan_count: int
    epoch: int


class PlcCore:
    """The simulated PLC's program (thread-safe).

    Parameters
    ----------
    min_margin_ticks : int
        An action arriving later than ``action_count - min_margin_ticks`` is
        refused as late (the PLC needs this long to stage its outputs).
    line_rate : float
        Free-running encoder rate, ticks per second, until the first
        :meth:`drive` (0: the counter only moves when driven).
    """

    def __init__(self, *, min_margin_ticks: int = 0, line_rate: float = 0.0) -> None:
        if int(min_margin_ticks) < 0:
            raise ValueError(f"min_margin_ticks must be >= 0, got {min_margin_ticks!r}")
        if not float(line_rate) >= 0:
            raise ValueError(f"line_rate must be >= 0 ticks per second, got {line_rate!r}")
        self.min_margin_ticks = int(min_margin_ticks)
        self._lock = threading.RLock()
        self._base = 0.0
        self._base_wall = time.perf_counter()
        self._rate = float(line_rate)
        self._last = 0
        self.epoch = 1
        self._armed: dict[int, tuple[Any, int]] = {}
        self._seen: dict[int, int] = {}          # id -> end count
        self.arrivals: list[ArrivalRecord] = []
        self.actuated: list[ActuationRecord] = []
        self._taken = 0
        self.statuses: list[LineStatus] = []
        self.lost_at_reboot: list[int] = []
        self.halted = False

    # ------------------------------------------------------------------ encoder
    @property
    def count(self) -> int:
        """Current encoder count (runs on at the drive rate, never backwards)."""
        with self._lock:
            c = int(self._base + (time.perf_counter() - self._base_wall) * self._rate)
            self._last = max(self._last, c)
            return self._last

    def drive(self, tick: float, rate: float = 0.0) -> int:
        """Set the encoder to the belt's count ``tick``; it then runs on at ``rate`` ticks/s.

        Executes every armed action whose count has been reached; returns the count.
        """
        with self._lock:
            self._base, self._base_wall, self._rate = float(tick), time.perf_counter(), max(float(rate), 0.0)
            c = self.count
            self._scan(c)
            return c

    def scan(self) -> None:
        """Execute the armed actions whose count the encoder has reached (the PLC's scan cycle)."""
        with self._lock:
            self._scan(self.count)

    def _scan(self, c: int) -> None:
        if self.halted:
            return
        due = [a for a, (act, _) in self._armed.items() if act.action_count <= c]
        for aid in sorted(due, key=lambda k: (self._armed[k][0].action_count, k)):
            act, arr = self._armed.pop(aid)
            # outputs are hardware-timed: the action happens at its count, the scan only finds it due
            self.actuated.append(ActuationRecord(act, arr, act.action_count, c, self.epoch))

    # ------------------------------------------------------------------ commands
    def submit(self, words: list[int]) -> tuple[int, int, int]:
        """Receive one action frame; return ``(status, arrival_count, epoch)``.

        A known id is acknowledged as ``DUPLICATE`` and not armed again; an
        action whose count is too near or past is ``LATE`` and not armed.
        """
        t = time.perf_counter()
        with self._lock:
            c = self.count
            self._scan(c)
            try:
                if len(words) != FRAME_WORDS:
                    raise ValueError("bad frame length")
                act = decode(list(words))
            except (ValueError, TypeError, IndexError):
                return INVALID, c, self.epoch
            aid = act.action_id
            if aid in self._seen:
                status = DUPLICATE
            elif isinstance(act, LineStatus):
                status = ARMED
                self.statuses.append(act)
            elif c > act.action_count - self.min_margin_ticks:
                status = LATE
            else:
                status = ARMED
                self._armed[aid] = (act, c)
            if aid not in self._seen:
                self._seen[aid] = act.end_count
                if len(self._seen) > 200_000:        # bounded memory: forget ids long past
                    self._seen = {k: e for k, e in self._seen.items() if e >= c - 1_000_000 or k in self._armed}
            self.arrivals.append(ArrivalRecord(aid, act.kind, act.action_count, c, STATUS_NAMES[status],
                                               self.epoch, t))
            return status, c, self.epoch

    def halt(self) -> None:
        """The PLC stops: nothing more is executed; armed actions and seen ids are lost."""
        with self._lock:
            self.halted = True
            self.lost_at_reboot.extend(self._armed)
            self._armed.clear()
            self._seen.clear()

    def boot(self) -> None:
        """The PLC starts again (after :meth:`halt`) with a new epoch."""
        with self._lock:
            if self.halted:
                self.halted = False
                self.epoch += 1

    def reboot(self) -> None:
        """Restart the PLC at once (:meth:`halt` then :meth:`boot`)."""
        self.halt()
        self.boot()

    def take_actuated(self) -> list[ActuationRecord]:
        """Actuations recorded since the previous call (for the twin's accounting)."""
        with self._lock:
            out = self.actuated[self._taken:]
            self._taken = len(self.actuated)
            return out

    @property
    def pending(self) -> int:
        """Armed actions not yet executed."""
        with self._lock:
            return len(self._armed)

    def actuated_jets(self) -> list[AirJet]:
        return [r.action for r in self.actuated if isinstance(r.action, AirJet)]

    def actuated_rejects(self) -> list[ProductReject]:
        return [r.action for r in self.actuated if isinstance(r.action, ProductReject)]


class PlcSimulator(ServerThread):
    """A PLC simulator server (OPC UA or Modbus TCP) on ``host:port``, in its own thread.

    Parameters
    ----------
    protocol : {"opcua", "modbus"}
    host : str
        Interface to bind (127.0.0.1 by default: loopback only).
    port : int
        TCP port; 0 picks a free one (read it back from :attr:`port`).
    core : PlcCore, optional
        The PLC's program (a new one by default).
    scan_period_s : float
        Period of the scan cycle that executes due actions between requests.

    Examples
    --------
    >>> sim = PlcSimulator("modbus").start()       # doctest: +SKIP
    >>> sim.uri                                     # doctest: +SKIP
    'modbus+tcp://127.0.0.1:50123'
    >>> sim.stop()                                  # doctest: +SKIP
    """

    def __init__(self, protocol: str, host: str = "127.0.0.1", port: int = 0, *, core: PlcCore | None = None,
                 scan_period_s: float = 0.002, opcua_nodes: Any = None, modbus_layout: Any = None) -> None:
        if protocol not in ("opcua", "modbus"):
            raise ValueError(f"protocol must be 'opcua' or 'modbus', got {protocol!r}")
        self.protocol = protocol
        self.host = str(host)
        self.port = int(port) or free_port(self.host)
        self.core = core or PlcCore()
        self.scan_period_s = float(scan_period_s)
        self.opcua_nodes = opcua_nodes
        self.modbus_layout = modbus_layout
        self._init_thread()
        self.starts = 0

    @property
    def uri(self) -> str:
        return plc_uri(self.protocol, self.host, self.port)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, timeout: float = 30.0) -> PlcSimulator:
        """Start serving (a restart after :meth:`stop` reboots the PLC: new epoch)."""
        if self.running:
            return self
        from foodvision.plc.stack import require_stack

        require_stack(self.protocol)
        self.core.boot()
        if not self._launch(f"plc-sim-{self.protocol}", timeout):
            self.stop()
            raise TimeoutError(f"PLC simulator ({self.protocol}) did not start on {self.host}:{self.port} "
                               f"within {timeout} s")
        if self._error is not None:
            err, self._error = self._error, None
            self._thread.join(5)
            self._thread = None
            raise RuntimeError(f"PLC simulator ({self.protocol}) could not start on {self.host}:{self.port}: "
                               f"{err}") from err
        self.starts += 1
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop serving; open connections are closed; the PLC halts (its armed actions are lost)."""
        if self._thread is None:
            return
        self.core.halt()
        self._shutdown(timeout)

    # ------------------------------------------------------------------ server thread
    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        if self.protocol == "opcua":
            from foodvision.plc.opcua import serve_plc
        else:
            from foodvision.plc.modbus import serve_plc
        async with serve_plc(self.core, self.host, self.port, self.opcua_nodes if self.protocol == "opcua"
                             else self.modbus_layout):
            self._ready.set()
            while not self._stop.is_set():
                self.core.scan()
                try:
                    await asyncio.wait_for(self._stop.wait(), self.scan_period_s)
                except TimeoutError:
                    pass
