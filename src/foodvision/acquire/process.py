"""Acquisition in a child process: frames handed over through a shared-memory ring buffer.

A camera grabbed in the process that also runs the pipeline competes with it for the
interpreter lock (the stack's grab and copy calls, the trigger pacing).  :class:`ProcessCamera`
moves the device into a child process (``multiprocessing``, *spawn*): the child opens and
configures the camera, triggers and grabs, and writes every delivered frame into a ring of
fixed-size slots in one ``multiprocessing.shared_memory`` segment, with its block id and
device timestamp.  The parent reads the ring; it is a camera as far as
:class:`~foodvision.acquire.source.CameraBlockSource` is concerned (``settings``, ``uri``,
``grab``, ``trigger``, ``buffers``), so encoder counts and gap detection are unchanged.

Single producer, single consumer
    The child alone advances the write sequence, the parent alone the read sequence; a
    ``multiprocessing.Semaphore`` counts the frames written and not yet read (the parent
    waits on it; its acquire/release are the memory barriers).
A full ring loses frames, never silently
    When the parent is ``slots`` frames behind, the child does not overwrite a slot: the
    frame is lost, counted in ``ring_overflows``, and its block id is missing from the
    stream, so the parent's :class:`~foodvision.acquire.frames.FrameCounter` sees the gap
    and the pipeline rejects its belt region, exactly as for a frame the network lost.
The child always ends
    After its ``frames``, on :meth:`ProcessCamera.close` (stop flag, then ``terminate``,
    then ``kill``), after ``max_timeouts`` grabs in a row that delivered nothing, and when
    its parent dies (it polls ``os.getppid()`` between grabs, every ``timeout_ms`` at the
    latest).  The parent unlinks the segment on close; if the parent itself is killed,
    ``multiprocessing``'s resource tracker unlinks it once both processes are gone.
"""

from __future__ import annotations

import logging
import os
import secrets
import select
import time
from dataclasses import dataclass, replace
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from foodvision.acquire.settings import CameraConfigError, CameraSettings

__all__ = ["AcquisitionSpec", "ProcessCamera", "SHM_PREFIX", "fastest_settings"]

logger = logging.getLogger(__name__)

#: Name prefix of the ring's shared-memory segments (``/dev/shm/fv-ring-...`` on Linux).
SHM_PREFIX = "fv-ring-"

# header (int64 words)
_W, _R, _OVERFLOW, _FAILED, _STATE, _DELIVERED, _LAST_BLOCK, _STOP, _CHILD_PID, _CHILD_CPU_NS = range(10)
_HEADER_WORDS = 16
_SLOT_META = 4            # block id, timestamp ns, rows, cols (int64)
_STARTING, _RUNNING, _ENDED, _FAILED_STATE = 0, 1, 2, 3


@dataclass(frozen=True)
class AcquisitionSpec:
    """What the acquisition child does (picklable: it crosses the process boundary).

    Parameters
    ----------
    uri : str
        ``pylon://...`` device (see :mod:`foodvision.acquire.pylon`).
    settings : CameraSettings
        Applied in the child, validated against the device's limits there.
    frames : int, optional
        Grabs before the child ends (default: until stopped).
    software_trigger : bool
        The child fires the frame-start triggers (``TriggerSource`` = ``Software``).
    image_feed : str, optional
        Emulated device only: the folder of image files it serves.
    fastest : bool
        Replace the settings' exposure and frame rate with the shortest exposure (at least
        100 us) and the highest frame rate the device accepts (a twin's run that goes as
        fast as the pipeline can).
    strategy : {"one_by_one", "latest"}
        pylon grab strategy.
    buffers : int
        The device's grab buffers.
    timeout_ms, max_timeouts : int
        Wait for one frame; grabs in a row without a frame before the child ends.
    emulators : int
        Emulated devices pylon creates in the child (``PYLON_CAMEMU``).
    wait_for_reader : bool
        With a full ring, wait for the reader before grabbing on (only meaningful with
        ``software_trigger``: the triggers are then held back, as a twin's belt that
        waits for the pipeline); default: the frame is lost (a gap), as on a line whose
        encoder does not wait.
    """

    uri: str
    settings: CameraSettings
    frames: int | None = None
    software_trigger: bool = False
    image_feed: str | None = None
    fastest: bool = False
    strategy: str = "one_by_one"
    buffers: int = 16
    timeout_ms: int = 2000
    max_timeouts: int = 3
    emulators: int = 1
    wait_for_reader: bool = False


def fastest_settings(cam: Any, settings: CameraSettings) -> CameraSettings:
    """``settings`` with the shortest exposure (at least 100 us) and the highest frame rate ``cam`` accepts.

    For a software-triggered device paced by the triggers (a twin): the device must never
    be what limits a run that goes as fast as the pipeline can.
    """
    expo = cam.feature("ExposureTimeAbs") or cam.feature("ExposureTime")
    rate = cam.feature("AcquisitionFrameRateAbs") or cam.feature("AcquisitionFrameRate")
    return replace(settings, exposure_us=float(max(expo.get("min", 100.0), 100.0)) if expo else None,
                   frame_rate_hz=float(rate["max"]) if rate else None)


class _Ring:
    """The shared-memory layout: a header of int64 words, then ``slots`` slots (meta + pixels)."""

    def __init__(self, shm: shared_memory.SharedMemory, slots: int, slot_bytes: int) -> None:
        self.shm, self.slots, self.slot_bytes = shm, int(slots), int(slot_bytes)
        buf = shm.buf
        self.header = np.ndarray((_HEADER_WORDS,), np.int64, buf, 0)
        self._stride = _SLOT_META * 8 + self.slot_bytes
        self._base = _HEADER_WORDS * 8

    @staticmethod
    def nbytes(slots: int, slot_bytes: int) -> int:
        return _HEADER_WORDS * 8 + int(slots) * (_SLOT_META * 8 + int(slot_bytes))

    def meta(self, k: int) -> np.ndarray:
        return np.ndarray((_SLOT_META,), np.int64, self.shm.buf, self._base + k * self._stride)

    def data(self, k: int, nbytes: int) -> np.ndarray:
        return np.ndarray((nbytes,), np.uint8, self.shm.buf, self._base + k * self._stride + _SLOT_META * 8)

    def release(self) -> None:
        self.header = None  # type: ignore[assignment]   # drop the views before closing the segment


def _child(spec: AcquisitionSpec, shm_name: str, slots: int, slot_bytes: int, bell: int, control: int,
           freed: int, ppid: int) -> None:  # pragma: no cover - runs in the child (tested through ProcessCamera)
    import json
    from multiprocessing import resource_tracker

    from foodvision.acquire.pylon import PylonCamera
    from foodvision.acquire.source import grab_loop

    shm = shared_memory.SharedMemory(name=shm_name)
    # the parent owns the segment (and unlinks it); this process's own tracker must not
    resource_tracker.unregister(shm._name, "shared_memory")  # noqa: SLF001 - the tracker's key
    ring = _Ring(shm, slots, slot_bytes)
    h = ring.header
    h[_CHILD_PID] = os.getpid()
    cam = m = None

    def say(*msg: Any) -> None:
        os.write(control, (json.dumps(msg, default=str) + "\n").encode())

    try:
        try:
            cam = PylonCamera(spec.uri, emulators=spec.emulators, buffers=spec.buffers).open()
            settings = fastest_settings(cam, spec.settings) if spec.fastest else spec.settings
            cam.configure(settings)
            if spec.image_feed is not None:
                cam.set_image_feed(spec.image_feed)
            cam.start(spec.strategy)
        except (CameraConfigError, ValueError) as exc:
            h[_STATE] = _FAILED_STATE
            say("error", str(exc))
            return
        say("ready", cam.device, settings.to_dict())
        h[_STATE] = _RUNNING

        def stopped() -> bool:
            return bool(h[_STOP]) or os.getppid() != ppid

        for block_id, ts, img in grab_loop(cam, frames=spec.frames, software_trigger=spec.software_trigger,
                                           timeout_ms=spec.timeout_ms, max_timeouts=spec.max_timeouts,
                                           stopped=stopped):
            h[_DELIVERED] += 1
            h[_LAST_BLOCK] = block_id
            h[_FAILED] = cam.failed_grabs
            w = int(h[_W])
            while spec.wait_for_reader and w - int(h[_R]) >= slots and not stopped():
                # triggered by the twin: the belt waits for the reader (a byte per slot it frees)
                if select.select([freed], [], [], 0.2)[0] and not os.read(freed, 4096):
                    break                 # the reader is gone
            h[_CHILD_CPU_NS] = time.process_time_ns()
            if w - int(h[_R]) >= slots or img.nbytes > slot_bytes:
                h[_OVERFLOW] += 1        # the frame is lost: its block id will be missing downstream
                continue
            k = w % slots
            ring.data(k, img.nbytes)[:] = img.reshape(-1).view(np.uint8)
            m = ring.meta(k)
            m[0], m[1], m[2], m[3] = block_id, ts, img.shape[0], img.shape[1]
            h[_W] = w + 1
            os.write(bell, b"\x01")       # one byte per frame written (the pipe orders it after the slot)
        h[_FAILED] = cam.failed_grabs
        h[_CHILD_CPU_NS] = time.process_time_ns()
    except BrokenPipeError:               # the reader is gone
        pass
    finally:
        h[_STATE] = _ENDED if h[_STATE] != _FAILED_STATE else _FAILED_STATE
        for fd in (bell, control, freed):  # end of file on the bell: the stream ended
            try:
                os.close(fd)
            except OSError:
                pass
        if cam is not None:
            cam.close()
        ring.release()
        h = m = None                      # drop the views of the segment before closing it
        try:
            shm.close()
        except BufferError:               # a view still alive: the exit closes it
            pass


def _child_main() -> None:  # pragma: no cover - the child's entry point
    """Entry point of the acquisition child: ``python -c 'from foodvision.acquire.process import _child_main; ...'``."""
    import pickle
    import sys

    args = pickle.loads(sys.stdin.buffer.read())
    os.environ.setdefault("PYLON_CAMEMU", str(max(1, args[0].emulators)))
    _child(*args)


class ProcessCamera:
    """A camera acquired by a child process, read from a shared-memory ring buffer.

    It has the members :class:`~foodvision.acquire.source.CameraBlockSource` uses
    (``uri``, ``settings``, ``buffers``, ``grab``, ``trigger``, ``failed_grabs``, ``ended``),
    so that ``CameraBlockSource(ProcessCamera(spec).open())`` is a block source whose
    acquisition does not share the reader's interpreter lock.

    Parameters
    ----------
    spec : AcquisitionSpec
        The device and what the child does with it.
    slots : int
        Frames the ring holds (the most the reader may lag before frames are lost).
    start_timeout_s : float
        Wait for the child to open and configure the device.

    Raises
    ------
    CameraConfigError
        From :meth:`open`: the device could not be opened or configured (the child's
        message, naming the feature), or the child did not start in time.

    Examples
    --------
    >>> from foodvision.acquire import CameraBlockSource, CameraSettings
    >>> spec = AcquisitionSpec("pylon://emulator", CameraSettings(width=256, height=64,
    ...                        trigger_source="Software"), frames=10, software_trigger=True)
    >>> with ProcessCamera(spec) as cam:                                   # doctest: +SKIP
    ...     blocks = list(CameraBlockSource(cam, first_block_id=0))
    """

    def __init__(self, spec: AcquisitionSpec, *, slots: int = 32, start_timeout_s: float = 60.0) -> None:
        from foodvision.acquire.pylon import parse_uri

        if not isinstance(spec, AcquisitionSpec):
            raise TypeError(f"spec must be an AcquisitionSpec, got {type(spec).__name__}")
        parse_uri(spec.uri)
        if isinstance(slots, bool) or int(slots) != slots or slots < 2:
            raise ValueError(f"slots must be an integer >= 2, got {slots!r}")
        if not start_timeout_s > 0:
            raise ValueError(f"start_timeout_s must be > 0, got {start_timeout_s!r}")
        self.spec = spec
        self.uri = spec.uri
        self.settings = spec.settings
        self.slots = int(slots)
        self.buffers = self.slots
        self.start_timeout_s = float(start_timeout_s)
        itemsize = 1 if spec.settings.bits == 8 else 2
        self.slot_bytes = int(spec.settings.width) * int(spec.settings.height) * itemsize
        self._dtype = np.uint8 if itemsize == 1 else np.uint16
        self.device: dict[str, Any] = {}
        self.timeouts = 0
        self.shm_name: str | None = None
        self._shm = None
        self._ring: _Ring | None = None
        self._proc = None
        self._bell: int | None = None
        self._freed: int | None = None
        self._credit, self._bell_eof = 0, False
        self.stats: dict[str, int] = {}
        self.exitcode: int | None = None

    # ------------------------------------------------------------------ lifetime
    def open(self) -> ProcessCamera:
        import json
        import pickle
        import select
        import subprocess
        import sys

        from foodvision.acquire.pylon import parse_uri

        self.shm_name = SHM_PREFIX + secrets.token_hex(6)
        self._shm = shared_memory.SharedMemory(name=self.shm_name, create=True,
                                               size=_Ring.nbytes(self.slots, self.slot_bytes))
        self._ring = _Ring(self._shm, self.slots, self.slot_bytes)
        self._ring.header[:] = 0
        bell_r, bell_w = os.pipe()
        ctl_r, ctl_w = os.pipe()
        freed_r, freed_w = os.pipe()
        os.set_blocking(freed_w, False)
        self._freed = freed_w if self.spec.wait_for_reader else None
        self._bell, self._credit, self._bell_eof = bell_r, 0, False
        # the child is a fresh pylon: it creates as many emulated devices as this one or the spec asks for,
        # and at least up to the device of the URI
        _serial, idx = parse_uri(self.uri)
        try:
            here = int(os.environ.get("PYLON_CAMEMU", "0"))
        except ValueError:
            here = 0
        env = {**os.environ, "PYLON_CAMEMU": str(max(1, here, self.spec.emulators, (idx or 0) + 1))}
        try:
            try:
                self._proc = subprocess.Popen(
                    [sys.executable, "-c", "from foodvision.acquire.process import _child_main; _child_main()"],
                    stdin=subprocess.PIPE, pass_fds=(bell_w, ctl_w, freed_r), env=env)
            finally:
                os.close(bell_w)
                os.close(ctl_w)
                os.close(freed_r)
                if self._freed is None:
                    os.close(freed_w)
            self._proc.stdin.write(pickle.dumps((self.spec, self.shm_name, self.slots, self.slot_bytes, bell_w,
                                                 ctl_w, freed_r, os.getpid())))
            self._proc.stdin.close()
            line = b""
            deadline = time.monotonic() + self.start_timeout_s
            while not line.endswith(b"\n"):
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([ctl_r], [], [], left)[0]:
                    raise CameraConfigError(f"camera {self.uri!r}: the acquisition process did not start within "
                                            f"{self.start_timeout_s:g} s")
                part = os.read(ctl_r, 65536)
                if not part:
                    raise CameraConfigError(f"camera {self.uri!r}: the acquisition process ended before the "
                                            f"device was ready (exit code {self._proc.wait(5)})")
                line += part
            msg = json.loads(line)
            if msg[0] == "error":
                raise CameraConfigError(msg[1])
            self.device = dict(msg[1])
            self.settings = CameraSettings(**msg[2])
        except BaseException:
            self.close()
            raise
        finally:
            os.close(ctl_r)
        logger.info("camera %s: acquisition process %d, ring of %d frames in shared memory %s", self.uri,
                    self._proc.pid, self.slots, self.shm_name)
        return self

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the child (flag, then terminate, then kill) and unlink the shared memory."""
        import subprocess

        if self._proc is not None:
            if self._ring is not None and self._ring.header is not None:
                self._ring.header[_STOP] = 1
            for end in (None, "terminate", "kill"):
                if end is not None:
                    logger.warning("camera %s: acquisition process %d did not stop; %s", self.uri, self._proc.pid,
                                   end)
                    getattr(self._proc, end)()
                try:
                    self.exitcode = self._proc.wait(timeout_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
            self._proc = None
        for name in ("_bell", "_freed"):
            fd = getattr(self, name)
            if fd is not None:
                os.close(fd)
                setattr(self, name, None)
        if self._ring is not None:
            self.stats = self._stats()
            self._ring.release()
            self._ring = None
        if self._shm is not None:
            self._shm.close()
            try:
                self._shm.unlink()
            except FileNotFoundError:
                pass
            self._shm = None

    def __enter__(self) -> ProcessCamera:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the camera members
    def _stats(self) -> dict[str, Any]:
        h = self._ring.header
        return {"ring_overflows": int(h[_OVERFLOW]), "child_failed_grabs": int(h[_FAILED]),
                "child_delivered": int(h[_DELIVERED]), "last_block_id": int(h[_LAST_BLOCK]),
                "child_cpu_s": int(h[_CHILD_CPU_NS]) * 1e-9}

    def acquisition_stats(self) -> dict[str, Any]:
        """``acquisition`` ("process"), ``ring_slots``, ``ring_overflows`` (frames lost at a full ring),
        ``child_cpu_s`` (the acquisition process's CPU time so far)."""
        s = self._stats() if self._ring is not None else self.stats
        return {"acquisition": "process", "ring_slots": self.slots, "ring_overflows": s.get("ring_overflows", 0),
                "child_cpu_s": round(s.get("child_cpu_s", 0.0), 4)}

    @property
    def ring_overflows(self) -> int:
        return self._stats()["ring_overflows"] if self._ring is not None else self.stats["ring_overflows"]

    @property
    def last_block_id(self) -> int | None:
        """The last block id the child acquired (delivered into the ring or lost at a full ring)."""
        s = self._stats() if self._ring is not None else self.stats
        return s.get("last_block_id") if s.get("child_delivered") else None

    @property
    def failed_grabs(self) -> int:
        s = self._stats() if self._ring is not None else self.stats
        return s["child_failed_grabs"] + self.timeouts

    @property
    def ended(self) -> bool:
        """The child ended (its doorbell pipe closed) and every frame it wrote was read."""
        return self._ring is None or (self._bell_eof and self._credit == 0)

    def trigger(self, timeout_ms: int = 2000) -> None:
        """Nothing: the child fires the triggers (``AcquisitionSpec.software_trigger``)."""

    def grab(self, timeout_ms: int = 2000) -> tuple[int, int, np.ndarray] | None:
        """The next frame from the ring, ``(block_id, timestamp_ns, image)``; None if none came in time
        or the stream ended (:attr:`ended`)."""
        ring = self._ring
        if ring is None:
            return None
        h = ring.header
        deadline = time.monotonic() + timeout_ms / 1000.0
        while self._credit == 0:
            # a frame is read only after its doorbell byte (written by the child after the slot
            # and the write sequence): the pipe orders the reads after the writes
            if self._bell_eof:
                return None               # the child ended and every frame it wrote was read
            left = deadline - time.monotonic()
            if left <= 0:
                self.timeouts += 1
                logger.warning("camera %s: no frame from the acquisition process within %d ms", self.uri,
                               timeout_ms)
                return None
            if select.select([self._bell], [], [], left)[0]:
                part = os.read(self._bell, 4096)
                if part:
                    self._credit += len(part)
                else:
                    self._bell_eof = True
        self._credit -= 1
        r = int(h[_R])
        k = r % self.slots
        m = ring.meta(k)
        block_id, ts, rows, cols = int(m[0]), int(m[1]), int(m[2]), int(m[3])
        n = rows * cols * np.dtype(self._dtype).itemsize
        img = ring.data(k, n).view(self._dtype).reshape(rows, cols).copy()
        h[_R] = r + 1
        if self._freed is not None:
            try:
                os.write(self._freed, b"\x01")
            except (BlockingIOError, BrokenPipeError):   # a full pipe is wake-up enough; a gone child reads no more
                pass
        return block_id, ts, img
