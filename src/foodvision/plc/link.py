"""The output link to the PLC: one sender thread, a bounded queue, acknowledgements and fail-safe.

:class:`PlcLink` takes line actions (:mod:`foodvision.plc.actions`) from the
pipeline without ever blocking it (:meth:`PlcLink.submit` puts into a bounded
queue and returns) and sends them in order from its own thread over a
transport (:class:`~foodvision.plc.opcua.OpcUaTransport` or
:class:`~foodvision.plc.modbus.ModbusTransport`).

Rules (``docs/plc.md``, "Fail-safe"):

* **Deadline.**  An action must reach the PLC at least ``margin_ticks`` before
  its action count.  The link reads the belt's encoder (``count_fn``) before
  every send; an action already past its deadline is not sent: it is *late*
  and handled fail-safe.  An action the PLC acknowledges as late is too.
* **Acknowledgement.**  Every send returns the PLC's status (armed,
  duplicate, late, invalid), its encoder count at arrival and its epoch.
  Each action's outcome is one audit record (:meth:`take_records`).
* **Reconnection** with exponential backoff (``backoff_s`` doubling up to
  ``backoff_max_s``).  An action whose send failed is re-sent with the same id
  after the reconnection; the PLC acknowledges an id it has seen as
  *duplicate* and does not execute it twice.  While the link is down every
  queued action whose deadline passes is *lost* and handled fail-safe.
* **PLC restart.**  A new epoch at reconnection means the PLC lost its armed
  actions: those still ahead are re-sent (same ids: the restarted PLC has not
  seen them), those whose count passed while the PLC was unreachable are
  handled fail-safe (the vision side cannot know whether they were executed).
* **Fail-safe** (:meth:`take_failed`): the owner applies its fallback to each
  failed action (the sorter: the dump gate over the action's ticks; the
  poultry line: the product is stopped).  The line status says why
  (:attr:`line_status`), and is sent to the PLC when it changes.
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from foodvision.plc.actions import ARMED, DUPLICATE, LATE, STATUS_NAMES, Action, LineStatus
from foodvision.plc.stack import require_stack

__all__ = ["PlcLink", "connect_transport", "parse_plc_uri", "plc_uri", "require_stack"]

logger = logging.getLogger(__name__)

#: a queue item asking the sender to read the PLC's encoder (:meth:`PlcLink.confirm`)
_HEARTBEAT = "heartbeat"


def parse_plc_uri(uri: str) -> tuple[str, str, int]:
    """``opc.tcp://HOST:PORT`` or ``modbus+tcp://HOST:PORT`` -> ``(protocol, host, port)``.

    Raises ``ValueError`` naming the accepted forms.
    """
    from urllib.parse import urlsplit

    s = urlsplit(str(uri))
    proto = {"opc.tcp": "opcua", "modbus+tcp": "modbus", "modbus": "modbus"}.get(s.scheme)
    try:
        port = s.port
    except ValueError:
        port = None
    if proto is None or not s.hostname or port is None:
        raise ValueError(f"PLC URI must be opc.tcp://HOST:PORT or modbus+tcp://HOST:PORT, got {uri!r}")
    return proto, s.hostname, int(port)


def plc_uri(protocol: str, host: str, port: int) -> str:
    """``(protocol, host, port)`` -> ``opc.tcp://HOST:PORT`` or ``modbus+tcp://HOST:PORT`` (the inverse of
    :func:`parse_plc_uri`)."""
    scheme = "opc.tcp" if protocol == "opcua" else "modbus+tcp"
    return f"{scheme}://{host}:{int(port)}"


def connect_transport(uri: str, *, timeout_s: float = 1.0, opcua_nodes: Any = None, modbus_layout: Any = None) -> Any:
    """A transport (not yet connected) for ``uri``."""
    proto, host, port = parse_plc_uri(uri)
    require_stack(proto)
    if proto == "opcua":
        from foodvision.plc.opcua import OpcUaTransport

        return OpcUaTransport(f"opc.tcp://{host}:{port}/", opcua_nodes, timeout_s=timeout_s)
    from foodvision.plc.modbus import ModbusTransport

    return ModbusTransport(host, port, modbus_layout, timeout_s=timeout_s)


class PlcLink:
    """Send line actions to a PLC from a thread of its own (see the module docstring).

    Parameters
    ----------
    transport : OpcUaTransport or ModbusTransport
        Not yet connected; the link connects it.
    count_fn : callable() -> int, optional
        The belt's encoder count now (the vision side's encoder input).  Without
        it the link uses the last count the PLC acknowledged.
    margin_ticks : int
        Required encoder margin at arrival, ticks.
    queue_size : int
        Bound of the queue; an action that finds it full is handled fail-safe
        (``overflow``): the pipeline never waits for the network.
    backoff_s, backoff_max_s : float
        First and largest wait between reconnection attempts, s.
    max_records : int
        Audit records held until :meth:`take_records` (older ones are counted
        in ``records_dropped``).
    id_base : int, optional
        High 31 bits of the action ids (default: random per link, so that the
        ids of a restarted vision computer never collide with those a running
        PLC has seen); the low 32 bits count.
    """

    def __init__(self, transport: Any, *, count_fn: Callable[[], int] | None = None, margin_ticks: int = 0,
                 queue_size: int = 4096, backoff_s: float = 0.05, backoff_max_s: float = 1.0,
                 max_records: int = 100_000, id_base: int | None = None) -> None:
        self.check_options(margin_ticks=margin_ticks, queue_size=queue_size, backoff_s=backoff_s,
                           backoff_max_s=backoff_max_s)
        self.transport = transport
        self.protocol = getattr(transport, "protocol", "?")
        self.count_fn = count_fn
        self.margin_ticks = int(margin_ticks)
        self.backoff_s, self.backoff_max_s = float(backoff_s), float(backoff_max_s)
        self._q: queue.Queue = queue.Queue(int(queue_size))
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self._busy = 0                        # queued or in flight
        self._owed: dict[int, int] = {}       # id -> action count of every action queued, in flight or re-owed
        self._retry: collections.deque = collections.deque()
        self._armed: dict[int, Action] = {}   # acknowledged in the current epoch, not yet past
        self._records: list[dict[str, Any]] = []
        self._failed: list[tuple[Action, str]] = []
        if id_base is None:
            import secrets

            id_base = 1 + secrets.randbelow((1 << 31) - 1)
        self.check_options(id_base=id_base)
        self._next_id = int(id_base) << 32
        self._epoch: int | None = None
        self._last_ack_count = 0
        self._contact_count = 0
        self._beat_for = -1                   # largest count a heartbeat was asked for and answered (confirm)
        self.connected = False
        self._attempts = 0
        self.closing = False
        self.max_records = int(max_records)
        self.records_dropped = 0
        self.stats = {"sent": 0, "acknowledged": 0, "late": 0, "lost": 0, "failed_safe": 0, "reconnects": 0,
                      "duplicates": 0, "resent": 0, "send_errors": 0, "plc_restarts": 0}
        self.latency_s: list[float] = []      # submit -> acknowledgement, wall seconds (bounded)
        #: action id -> wall time (``time.perf_counter``) of its submission (bounded like the records)
        self.submit_times: dict[int, float] = {}
        self.margins: list[int] = []          # action count - arrival count, ticks (bounded)
        self.last_error = ""
        self.line_status = {"state": "running", "reason": ""}
        self.status_history: list[dict[str, Any]] = []
        self._status_pending: str | None = None
        self._thread = threading.Thread(target=self._run, name=f"plc-link-{self.protocol}", daemon=True)
        self._thread.start()

    @staticmethod
    def check_options(*, margin_ticks: int = 0, queue_size: int = 1, backoff_s: float = 0.05,
                      backoff_max_s: float = 1.0, max_records: int = 1, id_base: int = 0) -> None:
        """Validate the link's options (raises ``ValueError`` naming the option)."""
        if int(margin_ticks) < 0:
            raise ValueError(f"margin_ticks must be >= 0, got {margin_ticks!r}")
        if int(queue_size) < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size!r}")
        if not 0 < float(backoff_s) <= float(backoff_max_s):
            raise ValueError(f"need 0 < backoff_s <= backoff_max_s, got {backoff_s!r}, {backoff_max_s!r}")
        if int(max_records) < 1:
            raise ValueError(f"max_records must be >= 1, got {max_records!r}")
        if not 0 <= int(id_base) < (1 << 31):
            raise ValueError(f"id_base must be in [0, 2**31), got {id_base!r}")

    # ------------------------------------------------------------------ pipeline side
    def new_id(self) -> int:
        """A new idempotent action id (re-sends reuse it)."""
        with self._lock:
            self._next_id += 1
            return self._next_id

    def count(self) -> int:
        """The belt's encoder count as the link sees it."""
        if self.count_fn is not None:
            return int(self.count_fn())
        return self._last_ack_count

    def submit(self, action: Action, submitted_at: float | None = None) -> bool:
        """Queue one action; never blocks.  False if the queue was full (the action is handled fail-safe).

        ``submitted_at`` is the decision's ``time.perf_counter()`` when it was
        taken elsewhere (another process on this machine: the clock is the
        system's monotonic clock); by default now.
        """
        t = time.perf_counter() if submitted_at is None else float(submitted_at)
        with self._lock:
            self._busy += 1
            self._owed[action.action_id] = action.action_count
            if len(self.submit_times) < self.max_records:
                self.submit_times[action.action_id] = t
        try:
            self._q.put_nowait((action, t))
            return True
        except queue.Full:
            with self._lock:
                self._busy -= 1
                self._owed.pop(action.action_id, None)
                self._fail(action, "overflow", None)
            return False

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every queued action is settled, or the link is down, or ``timeout``; True if settled."""
        end = time.monotonic() + float(timeout)
        with self._idle:
            while self._busy > 0 and not (self._disconnected_long()):
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._idle.wait(min(left, 0.05))
            return self._busy == 0

    def settle(self, timeout: float = 5.0) -> bool:
        """Wait until every queued action is settled (sent, or failed safe when its deadline passed), or ``timeout``."""
        end = time.monotonic() + float(timeout)
        with self._idle:
            while self._busy > 0:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._idle.wait(min(left, 0.05))
            return True

    def wait_due(self, tick: int, timeout: float = 5.0) -> bool:
        """Wait until every action whose deadline the encoder passes at ``tick`` is settled.

        An action is due when ``action count - margin_ticks <= tick``: the belt
        must not move to ``tick`` before the PLC has acknowledged it (or it
        has failed safe).  Actions further ahead stay in flight (pipelined).
        Returns early, False, when the link is down (the belt then runs on and
        the link fails what expires) or after ``timeout`` s.
        """
        end = time.monotonic() + float(timeout)
        lim = int(tick) + self.margin_ticks
        with self._idle:
            while any(c <= lim for c in self._owed.values()):
                left = end - time.monotonic()
                if left <= 0 or self._disconnected_long():
                    return False
                self._idle.wait(min(left, 0.05))
            return True

    def confirm(self, count: int, timeout: float = 5.0) -> bool:
        """Wait until the PLC has answered at an encoder count >= ``count`` (False when the link is down).

        After the belt has passed actions the PLC had armed, this tells the link
        that the PLC was alive when it executed them: if it restarts later, they
        are not among those the link cannot know about (handled fail-safe).
        An acknowledgement counts; otherwise the sender reads the PLC's encoder:
        an answer to a request sent when the vision side's encoder (the shared
        input) was at ``n`` shows the PLC alive at a count >= ``n``.
        """
        end = time.monotonic() + float(timeout)
        with self._idle:
            if self._contact_count >= int(count):
                return True
            if not self.connected:
                return False
        try:
            self._q.put_nowait((_HEARTBEAT, int(count)))
        except queue.Full:
            return False
        with self._idle:
            while self._contact_count < int(count):
                left = end - time.monotonic()
                if left <= 0 or not self.connected or self._beat_for >= int(count):
                    return False              # or its own heartbeat was answered below ``count``
                self._idle.wait(min(left, 0.05))
            return True

    def _heartbeat(self, target: int) -> None:
        sent_at = int(self._safe_count())
        try:
            c = int(self.transport.read_count())
        except (ConnectionError, OSError) as exc:
            self.connected = False
            self.last_error = str(exc)
            with self._lock:
                self._record({"type": "plc_link", "event": "disconnected", "protocol": self.protocol,
                              "error": str(exc)[:200], "count": int(self._safe_count())})
                self._set_status("fail_safe", "lost")
                self._idle.notify_all()
            return
        with self._lock:
            self._contact_count = max(self._contact_count, c, sent_at)
            self._last_ack_count = max(self._last_ack_count, c)
            self._beat_for = max(self._beat_for, target)
            self._idle.notify_all()

    def _disconnected_long(self) -> bool:
        return not self.connected and (self._epoch is not None or self._attempts > 0)

    def take_records(self) -> list[dict[str, Any]]:
        """Audit records since the previous call (one per action outcome, plus link events)."""
        with self._lock:
            out, self._records = self._records, []
            return out

    def take_failed(self) -> list[tuple[Action, str]]:
        """Actions handled fail-safe since the previous call, with the reason (``late``, ``lost``, ...)."""
        with self._lock:
            out, self._failed = self._failed, []
            return out

    def close(self, timeout: float = 10.0) -> None:
        """Send what is queued (within ``timeout``), then stop the thread and close the transport."""
        self.flush(timeout)
        self.closing = True
        self._thread.join(timeout)
        # anything still queued could not be sent: fail-safe
        while True:
            try:
                action, _ = self._q.get_nowait()
            except queue.Empty:
                break
            if action is _HEARTBEAT:
                continue
            with self._lock:
                self._busy -= 1
                self._owed.pop(action.action_id, None)
                self._fail(action, "lost", None)
        while self._retry:
            with self._lock:
                a = self._retry.popleft()
                self._fail(a, "lost", None)
                self._done(a)

    def summary(self) -> dict[str, Any]:
        """The ``plc`` block of a run's ``--json``."""
        import numpy as np

        lat = np.asarray(self.latency_s) * 1e3
        mar = np.asarray(self.margins, dtype=float)
        return {"protocol": self.protocol, "sent": self.stats["sent"], "acknowledged": self.stats["acknowledged"],
                "late": self.stats["late"], "failed_safe": self.stats["failed_safe"],
                "reconnects": self.stats["reconnects"], "lost": self.stats["lost"],
                "duplicates": self.stats["duplicates"], "resent": self.stats["resent"],
                "plc_restarts": self.stats["plc_restarts"], "send_errors": self.stats["send_errors"],
                "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
                "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else None,
                "margin_ticks_p01": float(np.percentile(mar, 1)) if mar.size else None,
                "margin_ticks_min": float(mar.min()) if mar.size else None,
                "line_status": dict(self.line_status), "status_changes": list(self.status_history),
                "last_error": self.last_error}

    # ------------------------------------------------------------------ bookkeeping (lock held)
    def _record(self, rec: dict[str, Any]) -> None:
        if len(self._records) >= self.max_records:
            self._records.pop(0)
            self.records_dropped += 1
        self._records.append(rec)

    def _fail(self, action: Action, reason: str, arrival: int | None) -> None:
        if isinstance(action, LineStatus):
            return
        self.stats["failed_safe"] += 1
        if reason in ("late",):
            self.stats["late"] += 1
        elif reason == "lost":
            self.stats["lost"] += 1
        self._failed.append((action, reason))
        self._record({"type": "plc_command", "protocol": self.protocol, "action": action.to_dict(),
                      "status": "not_executed", "arrival_count": arrival, "epoch": self._epoch,
                      "failed_safe": reason})
        self._set_status("fail_safe", reason)

    def _set_status(self, state: str, reason: str) -> None:
        if self.line_status["state"] != state or self.line_status["reason"] != reason:
            self.line_status = {"state": state, "reason": reason}
            self.status_history.append({"state": state, "reason": reason, "count": int(self._safe_count())})
            if len(self.status_history) > 1000:
                self.status_history.pop(0)
            self._status_pending = state

    def _safe_count(self) -> int:
        try:
            return self.count()
        except Exception:  # noqa: BLE001
            return self._last_ack_count

    def _done(self, action: Action) -> None:
        self._busy -= 1
        self._owed.pop(action.action_id, None)
        if self._busy <= 0:
            self._busy = 0
        self._idle.notify_all()

    # ------------------------------------------------------------------ sender thread
    def _run(self) -> None:
        wait = self.backoff_s
        while True:
            if self.closing and self._q.empty() and not self._retry:
                break
            if not self.connected:
                if self.closing:
                    break
                if not self._try_connect():
                    self._expire_while_down()
                    time.sleep(wait)
                    wait = min(wait * 2, self.backoff_max_s)
                    continue
                wait = self.backoff_s
            if self._status_pending is not None and self.connected:
                self._send_status()
            if self._retry:
                action, t_sub = self._retry.popleft(), None
            else:
                try:
                    action, t_sub = self._q.get(timeout=0.01)
                except queue.Empty:
                    self._prune()
                    continue
                if action is _HEARTBEAT:
                    self._heartbeat(t_sub)
                    continue
            self._send_one(action, t_sub)
        try:
            self.transport.close()
        except Exception:  # noqa: BLE001
            pass

    def _try_connect(self) -> bool:
        try:
            epoch = int(self.transport.connect())
        except (ConnectionError, OSError) as exc:
            self.last_error = str(exc)
            self._attempts += 1
            return False
        with self._lock:
            if self._epoch is not None:
                self._reconnected(epoch)
            self._epoch = epoch
            self.connected = True
        return True

    def _reconnected(self, epoch: int) -> None:
        """A connection re-established (lock held); a new epoch means the PLC restarted and lost its armed actions."""
        self.stats["reconnects"] += 1
        self._record({"type": "plc_link", "event": "reconnected", "protocol": self.protocol, "epoch": epoch,
                      "count": int(self._safe_count())})
        if epoch == self._epoch:
            return
        self.stats["plc_restarts"] += 1
        now = self._safe_count()
        redo = []
        for _aid, act in sorted(self._armed.items(), key=lambda kv: kv[1].action_count):
            if act.action_count - self.margin_ticks >= now:
                redo.append(act)
            elif act.action_count > self._contact_count:
                self._fail(act, "lost", None)
        self._armed.clear()
        self._retry.extend(redo)
        self._owed.update((a.action_id, a.action_count) for a in redo)
        self._busy += len(redo)               # owed again until the restarted PLC acknowledges them
        self.stats["resent"] += len(redo)
        self._epoch = epoch

    def _expire_while_down(self) -> None:
        """While disconnected: queued actions whose deadline passes are lost (fail-safe)."""
        now = self._safe_count()
        keep: list[tuple[Action, float]] = []
        with self._lock:
            self._set_status("fail_safe", "lost")
            while True:
                try:
                    item = self._q.get_nowait()
                except queue.Empty:
                    break
                if item[0] is _HEARTBEAT:
                    continue
                if item[0].action_count - self.margin_ticks < now:
                    self._fail(item[0], "lost", None)
                    self._done(item[0])
                else:
                    keep.append(item)
            for a in list(self._retry):
                if a.action_count - self.margin_ticks < now:
                    self._retry.remove(a)
                    self._fail(a, "lost", None)
                    self._done(a)
            self._idle.notify_all()
        for item in keep:            # order kept: nothing else puts while we hold the only consumer
            try:
                self._q.put_nowait(item)
            except queue.Full:
                with self._lock:
                    self._fail(item[0], "overflow", None)
                    self._done(item[0])

    def _prune(self) -> None:
        now = self._safe_count()
        with self._lock:
            for aid in [a for a, act in self._armed.items() if act.end_count < now - 10_000]:
                del self._armed[aid]

    def _send_status(self) -> None:
        state, self._status_pending = self._status_pending, None
        st = LineStatus(self.new_id(), state, self.line_status["reason"] if state != "running" else "",
                        max(0, int(self._safe_count())) & 0xFFFFFFFF)
        try:
            self.transport.send(st)
        except (ConnectionError, OSError) as exc:
            self.connected = False
            self.last_error = str(exc)
            self._status_pending = state

    def _send_one(self, action: Action, t_sub: float | None) -> None:
        now = self._safe_count()
        if action.action_count - self.margin_ticks < now:
            with self._lock:
                self._fail(action, "late", None)
                self._done(action)
            return
        try:
            status, arrival, epoch = self.transport.send(action)
        except (ConnectionError, OSError) as exc:
            self.connected = False
            self.last_error = str(exc)
            with self._lock:
                self.stats["send_errors"] += 1
                self._record({"type": "plc_link", "event": "disconnected", "protocol": self.protocol,
                              "error": str(exc)[:200], "count": int(now)})
                self._set_status("fail_safe", "lost")
                self._retry.appendleft(action)        # same id after reconnection: never executed twice
            return
        t_ack = time.perf_counter()
        with self._lock:
            self.stats["sent"] += 1
            if self._epoch is not None and epoch != self._epoch:
                # the transport re-opened its connection to a restarted PLC underneath: same rules as a reconnection
                self._reconnected(epoch)
            self._last_ack_count = max(self._last_ack_count, int(arrival))
            self._contact_count = int(arrival)
            name = STATUS_NAMES.get(status, "invalid")
            self._record({"type": "plc_command", "protocol": self.protocol, "action": action.to_dict(),
                          "status": name, "arrival_count": int(arrival), "epoch": int(epoch),
                          "margin_ticks": int(action.action_count - arrival), "failed_safe": None
                          if status in (ARMED, DUPLICATE) else ("late" if status == LATE else "invalid")})
            if status in (ARMED, DUPLICATE):
                self.stats["acknowledged"] += 1
                if status == DUPLICATE:
                    self.stats["duplicates"] += 1
                self._armed[action.action_id] = action
                if len(self.margins) < 1_000_000:
                    self.margins.append(int(action.action_count - arrival))
                    if t_sub is not None:
                        self.latency_s.append(t_ack - t_sub)
                self._set_status("running", "")
            else:
                self.stats["failed_safe"] += 1
                if status == LATE:
                    self.stats["late"] += 1
                self._failed.append((action, "late" if status == LATE else "invalid"))
                self._set_status("fail_safe", "late" if status == LATE else "invalid")
            self._done(action)
