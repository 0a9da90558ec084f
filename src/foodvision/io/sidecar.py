"""Line observers in a child process of their own: the line's process only pickles and writes to a pipe.

An observer run on a thread of the line's process competes with the line for the
interpreter lock: each time the line's thread releases it (in numpy, in a system call) a
busy observer thread may take it, and the line waits up to a switch interval (5 ms) to get
it back.  A :class:`ProcessObserver` is a :class:`~foodvision.io.observers.LineObserver`
whose events are pickled (protocol 5) on the line's thread and written, without blocking,
to a pipe; a child process reads the pipe and calls the real observer.  The line's
process runs no thread of its own for it.

Child process
    A fresh interpreter (``sys.executable``, the semantics of multiprocessing's
    ``'spawn'`` start method: nothing of the parent's threads, numba state or locks is
    inherited), started with :mod:`subprocess` so that the parent's ``__main__`` is not
    imported again.  It builds the observer with ``factory(*args, **kwargs)`` (all
    picklable: a class and plain values) and tells the parent it is ready, or why it
    could not start (the exception is raised again by :meth:`ProcessObserver.start`).
    Start it early, before the first block: it costs an interpreter start and the
    imports of the observer (``docs/web.md``, ``docs/records.md`` give the figures).
    Its standard output goes to the parent's standard error (a ``--json`` summary on
    stdout stays clean); ``SIGINT`` is ignored (the parent decides when it ends).
Delivery
    Events arrive in the order they were sent (a lossy observer's ``status``: the newest of
    a batch, after the batch's other events).  They are written in batches, at most every
    ``flush_interval_s`` (0.2 s; at once for ``run_start`` and ``run_end``), so that the
    child wakes a few times a second, not at every block.  The pipe holds up to 1 MiB (Linux
    ``F_SETPIPE_SZ``, within ``/proc/sys/fs/pipe-max-size``).  When it is full (the child
    is starved of CPU):

    * ``lossy=True`` (a live view): ``reject_image`` events are dropped and counted
      (``dropped``); ``status`` keeps only the newest one; every other event is kept;
    * every kept event waits, in order, in the parent's memory (``backlog``) and goes at
      the next event or at :meth:`~ProcessObserver.close`; the line's thread never
      blocks on the pipe.

    Nothing is lost while the child runs.  A database or network that is slow or down
    does not fill the pipe: the child keeps reading it (the records writer spools).
Errors
    An exception in one of the child's observer calls is sent back with its traceback and
    logged by the parent (logger ``foodvision.io.sidecar``); after
    ``max_errors`` of them the child stops calling the observer.  Log records of the
    child (level of the parent's ``foodvision`` logger and above) are re-emitted by the
    parent's loggers of the same names, read at most every 0.5 s on the line's thread and
    at :meth:`~ProcessObserver.close`.  A child that dies is noticed at the next write
    (a broken pipe): it is logged once with its exit code, later events are counted as
    ``lost``, and the line goes on.
Lifetime
    :meth:`~ProcessObserver.close` sends what is left, asks the child to close its
    observer (its ``close()`` return value is returned), and waits for the process
    (bounded by ``close_timeout_s``; then it is terminated, then killed, and always
    reaped).  The child ends by itself when the parent dies: end of file on its pipe,
    and a watchdog thread that notices that its parent process changed.  ``SIGTERM``
    makes the child close its observer before it exits.  An observer never closed is
    closed when the interpreter exits (:mod:`atexit`).

Child-side objects may define ``ready_info()`` (a picklable value sent with the ready
message, e.g. the port a server bound), ``close()`` (its return value is the result of
:meth:`~ProcessObserver.close`) and any method :meth:`~ProcessObserver.call` may call.
Inside the child, :func:`event_time` is the line's :func:`time.perf_counter` when the
event being handled was sent (``CLOCK_MONOTONIC``: one clock for all processes of the
machine), and :func:`dropped_before` the events the parent had dropped until then.
"""

from __future__ import annotations

import atexit
import errno
import fcntl
import json
import logging
import os
import pickle
import signal
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from foodvision import _log
from foodvision.io.observers import LineObserver

__all__ = ["ProcessObserver", "SidecarError", "event_time", "dropped_before"]

logger = logging.getLogger(__name__)

_EVENTS = ("run_start", "decisions", "commands", "reject_image", "status", "run_end")
_PIPE_BYTES = 1 << 20
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)
_POLL_S = 0.5
_BATCH_BYTES = 256 * 1024
_BOOT = ("import sys, json; sys.path[:0] = json.loads(sys.argv[1]); "
         "from foodvision.io.sidecar import _child_main; _child_main(int(sys.argv[2]), int(sys.argv[3]))")

#: line-side time of the event being handled, and the events the parent had dropped before it (child side)
_EVENT_T: float | None = None
_DROPPED = 0


def event_time() -> float:
    """The line's :func:`time.perf_counter` when the event being handled was sent (in a child), else now."""
    return _EVENT_T if _EVENT_T is not None else time.perf_counter()


def dropped_before() -> int:
    """In a child: events the parent dropped (``lossy``, pipe full) before the one being handled; else 0."""
    return _DROPPED


class SidecarError(RuntimeError):
    """The child process could not be started or did not answer."""


def _frame(obj: Any) -> bytes:
    """One message in the format of :class:`multiprocessing.connection.Connection` (big-endian length + pickle)."""
    body = pickle.dumps(obj, protocol=5)
    return struct.pack("!i", len(body)) + body


class ProcessObserver(LineObserver):
    """A line observer that runs ``factory(*args, **kwargs)`` in a child process.

    Parameters
    ----------
    factory : callable
        Picklable (a class or a module-level function) building the child's observer.
    args : sequence, optional
    kwargs : dict, optional
        Picklable arguments of ``factory``.
    lossy : bool
        A live view: when the pipe is full, drop ``reject_image`` events and keep only the
        newest ``status`` (see the module docstring); False: keep every event.
    name : str
        Name of the child in the logs.
    preload : sequence of str
        Modules the child imports before it reports ready (the classes of the events it
        will unpickle, e.g. ``foodvision.sorter.decision``), so that it does not import them
        during the run.
    flush_interval_s : float
        Events are written to the pipe in batches, at most this often (and at once for
        ``run_start``, ``run_end`` and when 256 kB wait), s: the child wakes up a few times a
        second instead of at every block.  0: write every event at once.
    start_timeout_s : float
        Longest wait for the child to be ready, s.
    close_timeout_s : float
        Longest wait for the child to close its observer and exit, s.
    max_errors : int
        The child stops calling its observer after this many exceptions.
    start : bool
        Start the child now (default); else call :meth:`start`.

    Notes
    -----
    Call it from one thread (the line's): events, :meth:`call` and :meth:`close` share the
    pipe without a lock.

    Attributes
    ----------
    pid : int or None
        The child's process id.
    info : object
        The child observer's ``ready_info()`` (None if it has none).
    sent, dropped, lost, errors : int
        Events written to the pipe, dropped (``lossy``, pipe full), lost (the child had
        died), exceptions reported by the child.
    backlog_max : int
        Most events that ever waited in the parent for room in the pipe.
    exitcode : int or None
        The child's exit status once it ended.
    """

    def __init__(self, factory: Callable[..., Any], args: Sequence[Any] = (), kwargs: dict[str, Any] | None = None,
                 *, lossy: bool = False, name: str = "observer", preload: Sequence[str] = (),
                 flush_interval_s: float = 0.2, start_timeout_s: float = 60.0, close_timeout_s: float = 30.0,
                 max_errors: int = 10, start: bool = True) -> None:
        if not callable(factory):
            raise TypeError(f"factory must be a callable (a class or a module-level function), got {factory!r}")
        if not float(flush_interval_s) >= 0:
            raise ValueError(f"flush_interval_s must be >= 0 seconds, got {flush_interval_s!r}")
        for pname, v in (("start_timeout_s", start_timeout_s), ("close_timeout_s", close_timeout_s)):
            if not float(v) > 0:
                raise ValueError(f"{pname} must be > 0 seconds, got {v!r}")
        if int(max_errors) < 1:
            raise ValueError(f"max_errors must be >= 1, got {max_errors!r}")
        self._spec = (factory, tuple(args), dict(kwargs or {}))
        try:
            self._spec_frame = _frame((*self._spec, list(preload), int(max_errors), _log.package_levels(), str(name)))
        except Exception as exc:
            raise TypeError(f"the factory and its arguments must be picklable to go to the child process: {exc}; "
                            "pass a class or module-level function and plain values") from None
        self.name = str(name)
        self.lossy = bool(lossy)
        self.start_timeout_s, self.close_timeout_s = float(start_timeout_s), float(close_timeout_s)
        self.pid: int | None = None
        self.info: Any = None
        self.events: frozenset[str] = frozenset()
        self.sent = self.dropped = self.lost = self.errors = 0
        self.backlog_max = 0
        self.exitcode: int | None = None
        self.result: Any = None
        self._proc: subprocess.Popen | None = None
        self._wfd: int | None = None
        self._back = None
        self._pending: deque[memoryview] = deque()
        self._off = 0
        self._latest: dict[str, tuple] = {}
        self._dead = False
        self._closed = False
        self._next_poll = 0.0
        self._next_flush = 0.0
        self._pending_bytes = 0
        self._full = False
        self.flush_interval_s = float(flush_interval_s)
        self._calls = 0
        self._replies: dict[int, tuple[bool, Any]] = {}
        if start:
            self.start()

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> ProcessObserver:
        """Start the child and wait until its observer is built; re-raises the child's exception if it failed.

        Raises
        ------
        SidecarError
            The child did not report ready within ``start_timeout_s`` or died first.
        """
        from multiprocessing.connection import Connection

        if self._proc is not None:
            return self
        t0 = time.perf_counter()
        r_ev, w_ev = os.pipe()
        r_back, w_back = os.pipe()
        try:
            fcntl.fcntl(w_ev, _F_SETPIPE_SZ, _PIPE_BYTES)
        except OSError:        # pipe-max-size lower: keep the default 64 KiB
            pass
        try:
            out = sys.__stderr__.fileno() if sys.__stderr__ is not None else subprocess.DEVNULL
        except (OSError, ValueError):      # no usable standard error (a service)
            out = subprocess.DEVNULL
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _BOOT, json.dumps(sys.path), str(r_ev), str(w_back)],
                pass_fds=(r_ev, w_back), stdin=subprocess.DEVNULL, stdout=out, close_fds=True)
        finally:
            os.close(r_ev)
            os.close(w_back)
        self.pid = self._proc.pid
        self._wfd = w_ev
        self._back = Connection(r_back, writable=False)
        atexit.register(self._at_exit)
        os.set_blocking(w_ev, True)
        os.write(w_ev, self._spec_frame)        # small: fits the empty pipe
        os.set_blocking(w_ev, False)
        deadline = time.monotonic() + self.start_timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not self._back.poll(min(left, 0.2)):
                if self._proc.poll() is not None:
                    self._reap()
                    raise SidecarError(f"the {self.name} process exited with code {self._proc.returncode} before it "
                                       "was ready; see its messages above")
                if left <= 0:
                    self._kill()
                    raise SidecarError(f"the {self.name} process was not ready within {self.start_timeout_s:g} s")
                continue
            try:
                msg = self._back.recv()
            except EOFError:
                self._proc.wait(5)
                self._reap()
                raise SidecarError(f"the {self.name} process exited with code {self._proc.returncode} before it "
                                   "was ready") from None
            if msg[0] == "ready":
                self.info, self.events = msg[1], frozenset(msg[2])
                break
            if msg[0] == "init_error":
                self._proc.wait(10)
                self._reap()
                raise msg[1]
            self._handle(msg)
        self.start_seconds = time.perf_counter() - t0
        logger.debug("%s process %d ready in %.3f s", self.name, self.pid, self.start_seconds)
        return self

    @property
    def alive(self) -> bool:
        """True while the child runs."""
        return self._proc is not None and self._proc.poll() is None

    def close(self, timeout: float | None = None) -> Any:
        """Send what is left, close the child's observer, wait for the child; return the observer's ``close()``.

        Returns None if the child had died (see ``exitcode``, logged) or did not answer in time.
        Calling it again returns the same result.
        """
        if self._closed or self._proc is None:
            return self.result
        self._closed = True
        atexit.unregister(self._at_exit)
        deadline = time.monotonic() + (self.close_timeout_s if timeout is None else float(timeout))
        self._flush_latest()
        if not self._dead:
            self._queue(_frame(("close",)))
            self._drain_until(deadline, lambda: self.result is not None or not self._back_open)
        self._reap(deadline)
        if self.exitcode not in (0, None) and not self._dead:
            logger.error("the %s process ended with code %s", self.name, self.exitcode)
        return self.result

    def call(self, method: str, *args: Any, timeout: float = 30.0, **kwargs: Any) -> Any:
        """Call ``method`` of the child's observer after every event sent so far; return its result.

        Raises
        ------
        SidecarError
            The child died, or did not answer within ``timeout`` s.
        Exception
            What the method raised in the child.
        """
        if self._dead or self._closed or self._proc is None:
            raise SidecarError(f"the {self.name} process is not running")
        self._calls += 1
        cid = self._calls
        self._flush_latest()
        self._queue(_frame(("call", cid, str(method), args, kwargs)))
        self._drain_until(time.monotonic() + float(timeout), lambda: cid in self._replies or self._dead)
        if cid not in self._replies:
            raise SidecarError(f"the {self.name} process did not answer {method}() within {timeout:g} s"
                               if not self._dead else f"the {self.name} process died (code {self.exitcode})")
        ok, value = self._replies.pop(cid)
        if not ok:
            raise value
        return value

    def __enter__(self) -> ProcessObserver:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ events (line thread)
    def run_start(self, meta: dict[str, Any]) -> None:  # noqa: D102
        self._event("run_start", (meta,))

    def decisions(self, records: Sequence[Any]) -> None:  # noqa: D102
        self._event("decisions", (list(records),))

    def commands(self, commands: Sequence[Any]) -> None:  # noqa: D102
        self._event("commands", (list(commands),))

    def reject_image(self, event: dict[str, Any]) -> None:  # noqa: D102
        self._event("reject_image", (event,), kind="lossy" if self.lossy else "keep")

    def status(self, state: dict[str, Any]) -> None:  # noqa: D102
        self._event("status", (state,), kind="latest" if self.lossy else "keep")

    def run_end(self, summary: dict[str, Any]) -> None:  # noqa: D102
        self._event("run_end", (summary,))

    def _event(self, name: str, args: tuple, kwargs: dict[str, Any] | None = None, kind: str = "keep") -> None:
        """Queue one event and write the batch when it is due; never blocks, never raises for the child's sake."""
        if name not in self.events:
            return
        if self._dead or self._closed:
            self.lost += 1
            return
        if kind == "lossy" and self._full:
            self.dropped += 1
            return
        msg = ("event", name, time.perf_counter(), self.dropped, args, kwargs or {})
        if kind == "latest":
            self._latest[name] = msg
        else:
            self._queue(_frame(msg))
        now = time.monotonic()
        if now >= self._next_flush or self._pending_bytes >= _BATCH_BYTES or name in ("run_start", "run_end"):
            self._next_flush = now + self.flush_interval_s
            self._flush_latest()
            self._full = not self._flush()
            if now >= self._next_poll:
                self._next_poll = now + _POLL_S
                self._poll()

    # ------------------------------------------------------------------ pipe (parent)
    def _queue(self, frame: bytes) -> None:
        self._pending.append(memoryview(frame))
        self._pending_bytes += len(frame)
        self.sent += 1
        if len(self._pending) > self.backlog_max:
            self.backlog_max = len(self._pending)

    def _flush_latest(self) -> None:
        if self._latest:
            msgs = list(self._latest.values())
            self._latest.clear()
            for m in msgs:
                self._queue(_frame(m))

    def _flush(self) -> bool:
        """Write what the pipe takes now; True when nothing waits any more."""
        while self._pending and not self._dead:
            buf = self._pending[0]
            try:
                n = os.write(self._wfd, buf[self._off:])
            except BlockingIOError:
                return False
            except OSError as exc:
                if exc.errno in (errno.EPIPE, errno.EBADF):
                    self._died()
                    return True
                raise
            self._off += n
            if self._off >= len(buf):
                self._pending.popleft()
                self._pending_bytes -= len(buf)
                self._off = 0
        return not self._pending

    def _died(self) -> None:
        self._dead = True
        self.lost += len(self._pending) + len(self._latest)
        self._pending.clear()
        self._pending_bytes = 0
        self._latest.clear()
        self._poll()
        try:
            code = self._proc.wait(5) if self._proc is not None else None
        except subprocess.TimeoutExpired:       # its pipe is closed but it runs on: end it
            self._kill()
            code = self._proc.returncode
        self.exitcode = code
        logger.error("the %s process died (exit code %s): its events are no longer delivered; the line goes on",
                     self.name, code)

    @property
    def _back_open(self) -> bool:
        return self._back is not None and not self._back.closed

    def _poll(self) -> None:
        """Handle what the child sent back (log records, errors, replies), without waiting."""
        try:
            while self._back_open and self._back.poll():
                self._handle(self._back.recv())
        except (EOFError, OSError):
            self._back.close()

    def _drain_until(self, deadline: float, done: Callable[[], bool]) -> None:
        """Write the pending frames and read the child's answers until ``done()`` or ``deadline``."""
        import select

        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                return
            empty = self._flush()
            if self._dead:
                return
            wl = [self._wfd] if not empty else []
            rl = [self._back.fileno()] if self._back_open else []
            if not rl and not wl:
                return
            r, _, _ = select.select(rl, wl, [], min(left, 0.5))
            if r:
                self._poll()

    def _handle(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == "log":
            _, name, level, text, extra = msg
            _log.emit_forwarded(name, level, text, extra, prefix=f"[{self.name} process] ")
        elif kind == "error":
            self.errors += 1
            logger.error("the %s process: its observer failed on %s:\n%s", self.name, msg[1], msg[2])
        elif kind == "result":
            self.result = msg[1]
        elif kind == "reply":
            self._replies[msg[1]] = (msg[2], msg[3])

    def _reap(self, deadline: float | None = None) -> None:
        """Wait for the child (then terminate, then kill it) and close the pipes."""
        p = self._proc
        if p is not None:
            try:
                p.wait(max(0.0, (deadline or time.monotonic()) - time.monotonic()) + 0.5)
            except subprocess.TimeoutExpired:
                logger.warning("the %s process did not exit in time: terminating it", self.name)
                self._kill()
            self.exitcode = p.returncode
        if self._back_open:
            self._poll()
            self._back.close()
        if self._wfd is not None:
            try:
                os.close(self._wfd)
            except OSError:
                pass
            self._wfd = None
        self._dead = True

    def _kill(self) -> None:
        p = self._proc
        for sig in (p.terminate, p.kill):
            sig()
            try:
                p.wait(3)
                return
            except subprocess.TimeoutExpired:
                continue

    def _at_exit(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter exit: best effort
            pass


# ---------------------------------------------------------------------- child side
def _overridden(obj: Any) -> list[str]:
    """The events ``obj`` handles: methods that are not :class:`LineObserver`'s no-ops."""
    out = []
    for ev in _EVENTS:
        fn = getattr(type(obj), ev, None)
        if fn is not None and fn is not getattr(LineObserver, ev):
            out.append(ev)
    return out


def _watch_parent(ppid: int) -> None:
    """Exit (closing the observer) when the parent process is gone."""
    while True:
        time.sleep(0.5)
        if os.getppid() != ppid:
            os.kill(os.getpid(), signal.SIGTERM)
            return


def _child_main(fd_in: int, fd_out: int) -> None:
    """Entry point of the child process (see the module docstring)."""
    global _EVENT_T, _DROPPED
    import importlib
    import traceback
    from multiprocessing.connection import Connection

    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def _term(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _term)
    cin, cout = Connection(fd_in, writable=False), Connection(fd_out, readable=False)
    lock = threading.Lock()

    def send(msg: tuple) -> None:
        with lock:
            cout.send(msg)

    threading.Thread(target=_watch_parent, args=(os.getppid(),), name="sidecar-watchdog", daemon=True).start()
    try:
        factory, args, kwargs, preload, max_errors, levels, name = cin.recv()
    except EOFError:
        return
    _log.forward_records(send, levels)
    try:
        for mod in preload:
            importlib.import_module(mod)
        target = factory(*args, **kwargs)
        info = target.ready_info() if hasattr(target, "ready_info") else None
    except BaseException as exc:  # noqa: BLE001 - told to the parent, which raises it
        try:
            pickle.dumps(exc)
        except Exception:  # noqa: BLE001
            exc = SidecarError(f"{type(exc).__name__}: {exc}")
        send(("init_error", exc))
        return
    send(("ready", info, _overridden(target)))
    errors = 0
    closed = False
    try:
        while True:
            try:
                msg = cin.recv()
            except EOFError:            # the parent closed the pipe or died
                break
            kind = msg[0]
            if kind == "event":
                if errors >= max_errors:
                    continue
                _, ev, t, _DROPPED, a, kw = msg
                _EVENT_T = t
                try:
                    getattr(target, ev)(*a, **kw)
                except Exception:  # noqa: BLE001 - reported; the line goes on
                    errors += 1
                    send(("error", ev, traceback.format_exc()))
                    if errors >= max_errors:
                        send(("log", __name__, logging.ERROR,
                              f"{name}: observer dropped after {errors} failures", {}))
                finally:
                    _EVENT_T = None
            elif kind == "call":
                _, cid, method, a, kw = msg
                try:
                    send(("reply", cid, True, getattr(target, method)(*a, **kw)))
                except Exception as exc:  # noqa: BLE001
                    try:
                        pickle.dumps(exc)
                    except Exception:  # noqa: BLE001
                        exc = SidecarError(f"{type(exc).__name__}: {exc}")
                    send(("reply", cid, False, exc))
            elif kind == "close":
                closed = True
                result = target.close() if hasattr(target, "close") else None
                send(("result", result))
                break
    finally:
        if not closed and hasattr(target, "close"):
            try:
                target.close()       # the parent is gone or ended us: finish what was received
            except Exception:  # noqa: BLE001
                pass
        try:
            cout.close()
        except OSError:
            pass
    if closed:
        # the observer is closed and its result sent: skip the interpreter's teardown (unloading numba,
        # SQLAlchemy, uvicorn takes a second or more), so that the line's command ends without waiting for it
        for f in (sys.stdout, sys.stderr):
            try:
                f.flush()
            except Exception:  # noqa: BLE001
                pass
        os._exit(0)
