"""The poultry rig through cameras: the X-ray line camera and the four CCDs as GenICam devices.

One device per **role**: ``xray`` (the X-ray line-scan camera) and one per CCD (``A1``,
``A2``, ``B1``, ``B2``: 3-D smart cameras that output the laser stripe's profile).  Every
device is frame-start triggered by the belt encoder, one frame = ``block`` consecutive
ticks, so the frames of the five devices with the same block id cover the same ticks.

Frames
------
``xray``
    ``Mono16``, ``block`` lines x ``n_pixels``: the raw detector lines.
a CCD role
    ``Mono16``, ``block`` profiles x ``2 cols``: per tick, the stripe's row code per column
    (1/64 pixel, 65535 = no stripe) in the first ``cols`` pixels, and its peak grey level in
    the next ``cols`` (a 3-D camera's range and reflectance components side by side,
    :func:`encode_profile_frame`).

Gaps
----
Each role has its own :class:`~foodvision.acquire.frames.FrameCounter`.  A frame lost by
any device makes every tick it covers a bad tick for the inspector: its X-ray lines are
zeros (a dropped line) and its profiles missing, so the products it touches are rejected
(fail-safe: not fully inspected); nothing is dropped silently.  The gaps are logged and
counted per role in :meth:`RigCameraSource.summary`.

Devices are acquired in child processes (:class:`~foodvision.acquire.process.ProcessCamera`).
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from foodvision.acquire.frames import FrameCounter
from foodvision.acquire.settings import CameraConfigError, CameraSettings
from foodvision.io.recording import ROW_MISSING, ROW_SCALE, decode_rows

__all__ = ["RIG_ROLES", "RigCameraSource", "camera_roles", "camera_source", "decode_profile_frame", "emulated_rig",
           "encode_profile_frame", "parse_roles"]

logger = logging.getLogger(__name__)

#: The roles of the poultry rig's devices.
RIG_ROLES = ("xray", "A1", "A2", "B1", "B2")
_ROW_MISSING, _ROW_SCALE = ROW_MISSING, ROW_SCALE      # the stripe-row codec of the recording format


def encode_profile_frame(row_code: np.ndarray, amp: np.ndarray) -> np.ndarray:
    """A CCD role's frame from stripe profiles: uint16 ``(n, 2 cols)``, row codes then grey levels.

    Parameters
    ----------
    row_code : ndarray of uint16, shape (n, cols)
        Stripe rows in 1/64 pixel (65535: no stripe).
    amp : ndarray of uint8, shape (n, cols)
        Peak grey levels.
    """
    row_code, amp = np.asarray(row_code), np.asarray(amp)
    if row_code.ndim != 2 or row_code.shape != amp.shape:
        raise ValueError(f"row_code and amp must be 2-D of the same shape, got {row_code.shape} and {amp.shape}")
    return np.concatenate([row_code.astype(np.uint16), amp.astype(np.uint16)], axis=1)


def decode_profile_frame(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(row code uint16 (n, cols), amp uint8 (n, cols))`` of a CCD role's frame (the inverse of
    :func:`encode_profile_frame`)."""
    frame = np.asarray(frame)
    if frame.ndim != 2 or frame.shape[1] % 2:
        raise ValueError(f"a profile frame has shape (n, 2 cols), got {frame.shape}")
    cols = frame.shape[1] // 2
    return frame[:, :cols].astype(np.uint16), np.minimum(frame[:, cols:], 255).astype(np.uint8)


def parse_roles(items: Any) -> dict[str, str]:
    """``{role: uri}`` from ``ROLE=URI`` strings (``--camera xray=pylon://emulator/0``).

    Raises
    ------
    ValueError
        An item without ``=``, an unknown or repeated role.
    """
    out: dict[str, str] = {}
    for it in items:
        role, sep, uri = str(it).partition("=")
        if not sep or not role or not uri:
            raise ValueError(f"expected ROLE=URI (roles {', '.join(RIG_ROLES)}), got {it!r}")
        if role not in RIG_ROLES:
            raise ValueError(f"role {role!r} is not one of the rig's ({', '.join(RIG_ROLES)})")
        if role in out:
            raise ValueError(f"role {role!r} given twice")
        out[role] = uri
    return out


class RigCameraSource:
    """The rig's ticks as the inspector's blocks (:class:`~foodvision.xray.block.TickBlock`), from five devices.

    Parameters
    ----------
    cameras : dict of str to camera
        ``{role: opened camera}`` for every role of :data:`RIG_ROLES`, each configured with
        ``Height`` = ``block`` (e.g. :class:`~foodvision.acquire.process.ProcessCamera`).
    dark, bright : array_like of uint16, shape (n_pixels,)
        The X-ray references acquired before the run.
    n_ticks : int, optional
        Ticks expected (for progress); default unknown.
    rig : dict, optional
        The public rig description (``pitch_mm``...), as a recording's manifest.
    timeout_ms : int
        Wait for one frame of one device.
    """

    def __init__(self, cameras: dict[str, Any], *, dark: Any, bright: Any, n_ticks: int | None = None,
                 rig: dict[str, Any] | None = None, timeout_ms: int = 5000) -> None:
        missing = [r for r in RIG_ROLES if r not in cameras]
        if missing:
            raise ValueError(f"cameras must have every role of the rig {RIG_ROLES}; missing {missing}")
        heights = {r: c.settings.height for r, c in cameras.items()}
        if len(set(heights.values())) != 1:
            raise CameraConfigError(f"Height: every device of the rig takes the same ticks per frame, got {heights}")
        self.cameras = dict(cameras)
        self.block = int(heights["xray"])
        self.n_pixels = int(cameras["xray"].settings.width)
        self.cols = {r: int(cameras[r].settings.width) // 2 for r in RIG_ROLES if r != "xray"}
        self.counters = {r: FrameCounter(self.block, 0, 0) for r in RIG_ROLES}
        self._refs = (np.asarray(dark, np.uint16).reshape(-1), np.asarray(bright, np.uint16).reshape(-1))
        self.n_ticks = n_ticks
        self.rig = dict(rig or {})
        self.timeout_ms = int(timeout_ms)
        self.bad_frames = 0
        self.ticks_out = 0

    def xray_references(self) -> tuple[np.ndarray, np.ndarray]:
        return self._refs

    def __len__(self) -> int:
        if self.n_ticks is None:
            raise TypeError("the number of ticks of a live rig is not known")
        return int(self.n_ticks)

    def _next(self, role: str) -> tuple[int, np.ndarray] | None:
        """The next delivered frame of ``role`` as ``(first tick, image)``; None at the end of its stream."""
        cam = self.cameras[role]
        while True:
            g = cam.grab(self.timeout_ms)
            if g is None:
                return None
            block_id, _ts, img = g
            try:
                first, _gap = self.counters[role].add(block_id)
            except ValueError as exc:
                logger.error("rig camera %s: %s", role, exc)
                continue
            return first, img

    def blocks(self, block: int | None = None) -> Iterator[Any]:
        """The blocks as the devices deliver them (``block`` is ignored: the devices' frame height is)."""
        from foodvision.xray.block import TickBlock

        pending: dict[str, tuple[int, np.ndarray] | None] = {r: self._next(r) for r in RIG_ROLES}
        k0 = 0
        while any(v is not None for v in pending.values()):
            firsts = [v[0] for v in pending.values() if v is not None]
            if not firsts:
                break
            k0 = min(firsts)
            n = self.block
            xray = np.zeros((n, self.n_pixels), np.uint16)
            prof = {r: (np.full((n, c), np.nan), np.zeros((n, c), np.uint8)) for r, c in self.cols.items()}
            complete = True
            for r in RIG_ROLES:
                v = pending[r]
                if v is None or v[0] != k0:       # this device's frame of these ticks was lost
                    complete = False
                    continue
                img = v[1]
                if r == "xray":
                    if img.shape != xray.shape:
                        complete = False
                    else:
                        xray[:] = img
                else:
                    code, amp = decode_profile_frame(img)
                    if code.shape != prof[r][1].shape:
                        complete = False
                    else:
                        prof[r] = (decode_rows(code, _ROW_SCALE, _ROW_MISSING), amp)
                pending[r] = self._next(r)
            if not complete:
                # fail-safe: a tick some device did not deliver is a bad tick (dropped X-ray line,
                # no profile) for every role, so the products it touches are rejected
                self.bad_frames += 1
                xray[:] = 0
                prof = {r: (np.full((n, c), np.nan), np.zeros((n, c), np.uint8)) for r, c in self.cols.items()}
                logger.warning("rig cameras: ticks %d-%d not delivered by every device; they are bad ticks", k0,
                               k0 + n - 1)
            if self.n_ticks is not None and k0 + n > self.n_ticks:      # the padding of the last frame
                n = max(0, int(self.n_ticks) - k0)
                xray = xray[:n]
                prof = {r: (a[:n], b[:n]) for r, (a, b) in prof.items()}
                if n == 0:
                    continue
            self.ticks_out = k0 + n
            yield TickBlock(k0, k0 + n, xray=xray, profiles=prof)
        for r, c in self.counters.items():
            c.end(getattr(self.cameras[r], "last_block_id", None))

    def summary(self) -> dict[str, Any]:
        return {"roles": {r: {"uri": self.cameras[r].uri, **self.counters[r].summary(),
                              **(self.cameras[r].acquisition_stats()
                                 if hasattr(self.cameras[r], "acquisition_stats") else {})} for r in RIG_ROLES},
                "block_ticks": self.block, "ticks": self.ticks_out, "bad_frames": self.bad_frames}


class emulated_rig:  # noqa: N801 - used as a context manager function
    """Serve a fillet pass through five emulated pylon devices (one child process each); yield the source.

    The pass's ticks (X-ray lines and stripe profiles, e.g. of the twin's recording, read
    with :func:`foodvision.xray.source.open_fillet_pass`) are written as frames of
    ``block`` ticks into one image-feed folder per role; each emulated device serves its
    folder, software-triggered, and :class:`RigCameraSource` assembles the blocks again.
    The last frame is padded to ``block`` ticks (with missing profiles and zero lines),
    which :attr:`RigCameraSource.n_ticks` leaves out.

    Parameters
    ----------
    segment : ProfileSegment-like
        Has ``n_ticks``, ``xray_lines()``, ``profiles()`` (row codes, amps), ``xray_references()``, ``rig``.
    roles : dict of str to str, optional
        ``{role: uri}``; default ``pylon://emulator/0`` .. ``/4`` in the order of :data:`RIG_ROLES`.
    block : int
        Ticks per frame.
    lose_frames : dict of str to iterable of int, optional
        ``{role: frames}`` (by delivery order) lost at the transport: a forced gap.
    folder : path-like, optional
        Where to write the feeds (default: a temporary folder, removed at the end).
    """

    def __init__(self, segment: Any, roles: dict[str, str] | None = None, *, block: int = 256,
                 lose_frames: dict[str, Any] | None = None, folder: str | os.PathLike | None = None) -> None:
        self.segment = segment
        self.roles = dict(roles or {r: f"pylon://emulator/{i}" for i, r in enumerate(RIG_ROLES)})
        if isinstance(block, bool) or int(block) != block or block < 1:
            raise ValueError(f"block must be a positive integer, got {block!r}")
        self.block = int(block)
        self.lose = {r: set(v) for r, v in (lose_frames or {}).items()}
        self._own = folder is None
        self.folder = Path(folder) if folder is not None else None
        self.cameras: dict[str, Any] = {}

    def _write_feeds(self) -> dict[str, tuple[int, int]]:
        import tifffile

        seg, b = self.segment, self.block
        xr = seg.xray_lines()
        prof = seg.profiles()
        n = int(seg.n_ticks)
        sizes = {"xray": (b, int(xr.shape[1]))}
        for r in RIG_ROLES[1:]:
            sizes[r] = (b, 2 * int(prof[r][0].shape[1]))
        for r in RIG_ROLES:
            (self.folder / r).mkdir(parents=True, exist_ok=True)
        for j, k0 in enumerate(range(0, n, b)):
            k1 = min(n, k0 + b)
            frames = {"xray": np.zeros(sizes["xray"], np.uint16)}
            frames["xray"][:k1 - k0] = np.asarray(xr[k0:k1])
            for r in RIG_ROLES[1:]:
                code = np.full((b, sizes[r][1] // 2), _ROW_MISSING, np.uint16)
                amp = np.zeros((b, sizes[r][1] // 2), np.uint8)
                code[:k1 - k0], amp[:k1 - k0] = np.asarray(prof[r][0][k0:k1]), np.asarray(prof[r][1][k0:k1])
                frames[r] = encode_profile_frame(code, amp)
            for r, img in frames.items():
                tifffile.imwrite(self.folder / r / f"frame-{j:08d}.tiff", img)
        self.n_frames = -(-n // b)
        return sizes

    def __enter__(self) -> RigCameraSource:
        from foodvision.acquire.process import AcquisitionSpec, ProcessCamera

        if self.folder is None:
            self.folder = Path(tempfile.mkdtemp(prefix="rig-feed-"))
        try:
            sizes = self._write_feeds()
            emus = 1 + max((int(u.rsplit("/", 1)[1]) for u in self.roles.values()
                            if u.startswith("pylon://emulator/") and u.rsplit("/", 1)[1].isdigit()), default=0)
            for r in RIG_ROLES:
                h, w = sizes[r]
                spec = AcquisitionSpec(self.roles[r], CameraSettings(width=w, height=h, pixel_format="Mono16",
                                                                    trigger_source="Software"),
                                       frames=self.n_frames, software_trigger=True, image_feed=str(self.folder / r),
                                       fastest=True, wait_for_reader=True, emulators=emus)
                self.cameras[r] = _Losing(ProcessCamera(spec, slots=8).open(), self.lose.get(r, ()))
            dark, bright = self.segment.xray_references()
            return RigCameraSource(self.cameras, dark=dark, bright=bright, n_ticks=int(self.segment.n_ticks),
                                   rig=getattr(self.segment, "rig", None))
        except BaseException:
            self.__exit__()
            raise

    def __exit__(self, *exc: object) -> None:
        for c in self.cameras.values():
            c.close()
        self.cameras = {}
        if self._own and self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)


class _Losing:
    """A camera whose frames ``lose`` (by delivery order) are lost at the transport (fault tests)."""

    def __init__(self, cam: Any, lose: Any) -> None:
        self._cam, self._lose, self._k = cam, set(lose), 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._cam, name)

    def grab(self, timeout_ms: int = 2000):
        while True:
            g = self._cam.grab(timeout_ms)
            if g is None:
                return None
            k, self._k = self._k, self._k + 1
            if k not in self._lose:
                return g


def camera_roles(cameras: Any = (), line_config: Any = None) -> dict[str, str]:
    """``{role: uri}`` of the rig's devices from ``--camera`` items and a line configuration file.

    ``cameras`` items are ``ROLE=URI`` or ``emulator`` (every role on pylon's emulator,
    ``pylon://emulator/0`` .. ``/4`` in the order of :data:`RIG_ROLES`); the line file's
    ``[cameras.<role>]`` tables whose role is one of :data:`RIG_ROLES` come first, the
    options override them.  Every role must end up with a device.

    Raises
    ------
    ValueError
        A malformed item, an unknown role, or a role without a device.
    """
    roles: dict[str, str] = {}
    if line_config is not None:
        roles.update({r: e.uri for r, e in line_config.cameras.items() if r in RIG_ROLES})
    items = list(cameras)
    if "emulator" in items:
        items.remove("emulator")
        roles.update({r: f"pylon://emulator/{i}" for i, r in enumerate(RIG_ROLES)})
    roles.update(parse_roles(items))
    missing = [r for r in RIG_ROLES if r not in roles]
    if missing:
        raise ValueError(f"the rig needs a device for every role {', '.join(RIG_ROLES)}; missing "
                         f"{', '.join(missing)} (give --camera ROLE=URI, --camera emulator, or [cameras.ROLE] in "
                         "the line configuration file)")
    return roles


def camera_source(recording: Any, roles: dict[str, str], *, block: int = 256) -> emulated_rig:
    """The context manager of ``rig inspect RECORDING --camera ...``: the recording's fillet pass
    (a TIFF recording or a rig store) served by the emulated devices of ``roles``.

    Raises
    ------
    CameraConfigError
        A role on a device that is not pylon's emulator: a live rig also acquires its X-ray
        references (dark, bright) before the run, which this build does not do yet.
    """
    live = {r: u for r, u in roles.items() if not u.startswith("pylon://emulator")}
    if live:
        raise CameraConfigError(f"rig devices {live}: only emulated devices (pylon://emulator/N) are served by "
                                "this build; a live rig's acquisition of the X-ray references is not built yet")
    from foodvision.xray.source import open_fillet_pass

    return emulated_rig(open_fillet_pass(recording), roles, block=block)
