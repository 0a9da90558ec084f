"""Helpers of the tests that start processes: which children of this process run (Linux /proc)."""

import os
import time


def running(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def wait_gone(pid: int, timeout: float) -> bool:
    """Poll until ``pid`` ended (or ``timeout`` s pass); True if it did."""
    t_end = time.monotonic() + timeout
    while running(pid) and time.monotonic() < t_end:
        time.sleep(0.05)
    return not running(pid)


#: children of this process when the current test started (set by the ``_child_baseline``
#: fixture of tests/conftest.py): e.g. the reusable joblib workers of an earlier test
BASELINE: set[int] = set()


def mark_baseline() -> None:
    """Remember this process's children now: :func:`children` leaves them out."""
    BASELINE.clear()
    BASELINE.update(children(all_=True))


def children(all_: bool = False) -> list[int]:
    """Process ids whose parent is this process (zombies included: a child not reaped is one).

    Children that already ran when the test started are left out (``all_``: counted). The
    standard library's ``multiprocessing`` resource tracker is not counted: one per process,
    started by the first spawned child or shared-memory segment, it lives as long as its
    parent and ends with it.
    """
    me, out = os.getpid(), []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) != me:
                        continue
                with open(f"/proc/{d}/cmdline", "rb") as f:
                    if b"multiprocessing.resource_tracker" in f.read():
                        continue
                if all_ or int(d) not in BASELINE:
                    out.append(int(d))
            except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
                pass
    return out


def kill_when_ready(args: list[str], ready, *, timeout_s: float = 60.0, what: str = "the writer") -> None:
    """Start the Python script ``args`` (``sys.executable args...``), poll ``ready()`` until it is true
    (a reader that fails to open a half-written output raises FileNotFoundError or ValueError:
    polled again), then kill the process with SIGKILL and reap it; fail the test if it never got ready."""
    import signal
    import subprocess
    import sys

    import pytest

    proc = subprocess.Popen([sys.executable, *map(str, args)], env={**os.environ})
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                if ready():
                    break
            except (FileNotFoundError, ValueError):
                pass
            time.sleep(0.05)
        else:
            pytest.fail(f"{what} stored nothing within {timeout_s:g} s")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
