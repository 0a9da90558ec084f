"""Basler pylon cameras through ``pypylon`` (GigE Vision, USB3 Vision, pylon's camera emulator).

URIs
----
``pylon://``
    the first device pylon finds;
``pylon://SERIAL``
    the device with that serial number (``foodvision camera list`` shows them);
``pylon://emulator`` / ``pylon://emulator/N``
    pylon's camera emulator (device N, from 0), which pypylon's wheel carries: a
    GenICam device with pylon's own transport layer and an image-file feed, used by
    the tests, the benchmark and the digital twin.  Emulated devices exist only when
    ``PYLON_CAMEMU`` is set before pylon starts; :func:`list_cameras` and
    :class:`PylonCamera` set it (to ``emulators``) when they are the first to load pylon.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from foodvision.acquire.frames import Frame
from foodvision.acquire.settings import CameraConfigError, CameraSettings, check_feature

__all__ = ["PylonCamera", "list_cameras", "parse_uri"]

logger = logging.getLogger(__name__)

SCHEME = "pylon://"


def _pylon(emulators: int = 1):
    os.environ.setdefault("PYLON_CAMEMU", str(int(emulators)))
    try:
        from pypylon import genicam, pylon
    except ImportError as exc:  # pragma: no cover - the extra is part of the test install
        raise CameraConfigError("the pylon camera stack needs the 'camera' extra: pip install "
                                "'foodvision[camera]'") from exc
    return pylon, genicam


def parse_uri(uri: str) -> tuple[str, int | None]:
    """``(serial, emulator index)`` of a ``pylon://`` URI (serial ``""``: first device).

    Raises
    ------
    ValueError
        Not a ``pylon://`` URI.
    """
    if not isinstance(uri, str) or not uri.startswith(SCHEME):
        raise ValueError(f"camera URI must start with {SCHEME!r} (pylon://, pylon://SERIAL, pylon://emulator/N), "
                         f"got {uri!r}")
    rest = uri[len(SCHEME):].strip("/")
    if rest == "emulator" or rest.startswith("emulator/"):
        idx = rest.split("/", 1)[1] if "/" in rest else "0"
        if not idx.isdigit():
            raise ValueError(f"camera URI {uri!r}: emulator index must be a number, e.g. pylon://emulator/0")
        return "", int(idx)
    return rest, None


def _describe(dev: Any) -> dict[str, str]:
    return {"uri": SCHEME + (dev.GetSerialNumber() or ""), "vendor": dev.GetVendorName(),
            "model": dev.GetModelName(), "serial": dev.GetSerialNumber(), "device_class": dev.GetDeviceClass(),
            "name": dev.GetFullName()}


def list_cameras(emulators: int = 1) -> list[dict[str, str]]:
    """Every device the pylon stack sees (``uri``, ``vendor``, ``model``, ``serial``, ``device_class``)."""
    pylon, _ = _pylon(emulators)
    return [_describe(d) for d in pylon.TlFactory.GetInstance().EnumerateDevices()]


class PylonCamera:
    """One pylon camera: configure, acquire frames with block id, timestamp and encoder count.

    Parameters
    ----------
    uri : str
        See the module notes.
    emulators : int
        Emulated devices to create if this is the first use of pylon in the process.
    buffers : int
        Grab buffers (``MaxNumBuffer``).

    Examples
    --------
    >>> from foodvision.acquire import CameraSettings
    >>> with PylonCamera("pylon://emulator") as cam:        # doctest: +SKIP
    ...     cam.configure(CameraSettings(width=1500, height=128, trigger_source="Software"))
    ...     cam.start(); cam.trigger(); frame = cam.grab()
    """

    def __init__(self, uri: str = "pylon://emulator", *, emulators: int = 1, buffers: int = 16) -> None:
        self.uri = uri
        self.serial, self.emulator = parse_uri(uri)
        if int(buffers) < 1:
            raise ValueError(f"buffers must be >= 1, got {buffers!r}")
        self.buffers = int(buffers)
        self._pylon, self._genicam = _pylon(max(emulators, (self.emulator or 0) + 1))
        self._cam = None
        self.settings: CameraSettings | None = None
        self.failed_grabs = 0

    # ------------------------------------------------------------------ device
    def open(self) -> PylonCamera:
        pylon = self._pylon
        tlf = pylon.TlFactory.GetInstance()
        devs = list(tlf.EnumerateDevices())
        if self.emulator is not None:
            devs = [d for d in devs if d.GetDeviceClass() == "BaslerCamEmu"]
            if self.emulator >= len(devs):
                raise CameraConfigError(f"camera {self.uri!r}: pylon has {len(devs)} emulated device(s); set "
                                        f"PYLON_CAMEMU to at least {self.emulator + 1} before pylon starts")
            dev = devs[self.emulator]
        elif self.serial:
            match = [d for d in devs if d.GetSerialNumber() == self.serial]
            if not match:
                raise CameraConfigError(f"camera {self.uri!r} not found; pylon sees: "
                                        + (", ".join(SCHEME + d.GetSerialNumber() for d in devs) or "no device"))
            dev = match[0]
        else:
            if not devs:
                raise CameraConfigError("no camera found by pylon (pylon:// asks for the first one)")
            dev = devs[0]
        self._cam = pylon.InstantCamera(tlf.CreateDevice(dev))
        self._cam.Open()
        self._cam.MaxNumBuffer.Value = self.buffers
        self.device = _describe(dev)
        logger.info("camera %s opened: %s %s", self.uri, self.device["vendor"], self.device["model"])
        return self

    def close(self) -> None:
        if self._cam is not None:
            if self._cam.IsGrabbing():
                self._cam.StopGrabbing()
            self._cam.Close()
            self._cam = None

    def __enter__(self) -> PylonCamera:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_emulator(self) -> bool:
        return self.device.get("device_class") == "BaslerCamEmu"

    # ------------------------------------------------------------------ features
    def _node(self, name: str):
        try:
            return self._cam.GetNodeMap().GetNode(name)
        except Exception:  # noqa: BLE001 - pylon raises its own types for unknown nodes
            return None

    def feature_names(self) -> set[str]:
        return {n.GetNode().GetName() for n in self._cam.GetNodeMap().GetNodes()}

    def feature(self, name: str) -> dict[str, Any]:
        """Value, kind and limits of one GenICam feature (``{}`` if the device lacks it)."""
        g = self._genicam
        n = self._node(name)
        if n is None or not g.IsAvailable(n):
            return {}
        out: dict[str, Any] = {"name": name, "writable": bool(g.IsWritable(n))}
        if isinstance(n, g.IEnumeration):
            v = n.GetValue() if g.IsReadable(n) else None
            out.update(kind="enum", value=v if v is None or isinstance(v, str) else v.GetSymbolic(),
                       symbols=tuple(n.Symbolics))
        elif isinstance(n, g.IInteger):
            out.update(kind="int", value=n.GetValue() if g.IsReadable(n) else None, min=n.GetMin(), max=n.GetMax(),
                       inc=n.GetInc())
        elif isinstance(n, g.IFloat):
            out.update(kind="float", value=n.GetValue() if g.IsReadable(n) else None, min=n.GetMin(),
                       max=n.GetMax())
        elif isinstance(n, g.IBoolean):
            out.update(kind="bool", value=n.GetValue() if g.IsReadable(n) else None)
        elif isinstance(n, g.IString):
            out.update(kind="str", value=n.GetValue() if g.IsReadable(n) else None)
        else:
            out.update(kind="other", value=None)
        return out

    def set_feature(self, name: str, value: Any) -> None:
        """Set one feature after checking it against the device's limits (error names the feature)."""
        f = self.feature(name)
        if not f:
            raise CameraConfigError(f"{name}: the device {self.uri!r} has no such feature")
        if not f["writable"]:
            raise CameraConfigError(f"{name}: not writable on {self.uri!r} now (is acquisition running?)")
        check_feature(name, value, f["kind"], minimum=f.get("min"), maximum=f.get("max"), inc=f.get("inc"),
                      symbols=f.get("symbols", ()))
        n = self._node(name)
        if f["kind"] == "enum":
            n.FromString(str(value))
        elif f["kind"] == "int":
            n.SetValue(int(value))
        elif f["kind"] == "float":
            n.SetValue(float(value))
        else:
            n.SetValue(value)

    def configure(self, settings: CameraSettings) -> None:
        """Set ``settings`` (every feature validated first, so nothing is half-set on an error)."""
        if not isinstance(settings, CameraSettings):
            raise TypeError(f"settings must be a CameraSettings, got {type(settings).__name__}")
        names = self.feature_names()
        pairs = settings.features(names)
        for name, value in pairs:      # validate all before setting any
            f = self.feature(name)
            if not f:
                if name in ("OffsetX",) and value == 0:
                    continue
                if name == "TriggerSelector":
                    continue
                raise CameraConfigError(f"{name}: the device {self.uri!r} has no such feature")
            if name in ("Width", "Height"):
                f = {**f, "max": max(f["max"], self._sensor_max(name))}
            check_feature(name, value, f["kind"], minimum=f.get("min"), maximum=f.get("max"), inc=f.get("inc"),
                          symbols=f.get("symbols", ()))
        if "OffsetX" in names:
            self.set_feature("OffsetX", 0)
        for name, value in pairs:
            if self.feature(name):
                self.set_feature(name, value)
        self.settings = settings
        logger.info("camera %s configured: %s", self.uri, settings.to_dict())

    def _sensor_max(self, name: str) -> int:
        f = self.feature("SensorWidth" if name == "Width" else "SensorHeight")
        return int(f.get("value") or 0)

    def set_image_feed(self, folder: str | os.PathLike) -> None:
        """Emulator only: serve the image files of ``folder`` (sorted by name) instead of a test pattern."""
        if not self.is_emulator:
            raise CameraConfigError(f"ImageFilename: {self.uri!r} is not pylon's emulator; only an emulated "
                                    "device has an image-file feed")
        folder = Path(folder)
        if not folder.is_dir() or not any(folder.iterdir()):
            raise CameraConfigError(f"ImageFilename: expected a folder of image files, got '{folder}'")
        self.set_feature("TestImageSelector", "Off")
        self.set_feature("ImageFileMode", "On")
        self._node("ImageFilename").SetValue(str(folder))

    def info(self) -> dict[str, Any]:
        """The device and the features a line configures, with current values and limits."""
        feats = {}
        for name in ("Width", "Height", "OffsetX", "SensorWidth", "SensorHeight", "PixelFormat", "ExposureTime",
                     "ExposureTimeAbs", "AcquisitionFrameRate", "AcquisitionFrameRateAbs", "AcquisitionLineRate",
                     "TriggerSelector", "TriggerMode", "TriggerSource", "ChunkModeActive", "GevTimestampTickFrequency"):
            f = self.feature(name)
            if f:
                feats[name] = {k: v for k, v in f.items() if k != "name"}
        return {**self.device, "features": feats}

    # ------------------------------------------------------------------ acquisition
    def start(self, strategy: str = "one_by_one") -> None:
        """Start grabbing: ``"one_by_one"`` keeps every frame (a slow reader backs up the
        stack's queue until its buffers run out, then the device drops frames: block-id
        gaps); ``"latest"`` keeps only the newest frames."""
        p = self._pylon
        strategies = {"one_by_one": p.GrabStrategy_OneByOne, "latest": p.GrabStrategy_LatestImages}
        if strategy not in strategies:
            raise ValueError(f"strategy must be one of {', '.join(strategies)}, got {strategy!r}")
        if strategy == "latest":
            self._cam.OutputQueueSize.Value = max(1, self.buffers // 2)
        self._cam.StartGrabbing(strategies[strategy])

    def stop(self) -> None:
        if self._cam is not None and self._cam.IsGrabbing():
            self._cam.StopGrabbing()

    def trigger(self, timeout_ms: int = 2000) -> None:
        """Fire a software frame-start trigger (``TriggerSource`` = ``Software``)."""
        p = self._pylon
        self._cam.WaitForFrameTriggerReady(int(timeout_ms), p.TimeoutHandling_ThrowException)
        self._cam.ExecuteSoftwareTrigger()

    def grab(self, timeout_ms: int = 2000) -> tuple[int, int, np.ndarray] | None:
        """The next frame as ``(block_id, timestamp_ns, image)``; None on a failed or timed-out grab (logged)."""
        p = self._pylon
        r = self._cam.RetrieveResult(int(timeout_ms), p.TimeoutHandling_Return)
        if r is None or not r.IsValid():
            self.failed_grabs += 1
            logger.warning("camera %s: no frame within %d ms", self.uri, timeout_ms)
            return None
        try:
            if not r.GrabSucceeded():
                self.failed_grabs += 1
                logger.warning("camera %s: grab failed (%s: %s)", self.uri, r.GetErrorCode(),
                               r.GetErrorDescription())
                return None
            img = np.array(r.Array, copy=True)
            return int(r.BlockID), int(r.TimeStamp), img
        finally:
            r.Release()

    def frame(self, counter, timeout_ms: int = 2000) -> tuple[Frame | None, Any]:
        """The next frame with its encoder count from ``counter`` (a :class:`FrameCounter`), and the gap before it."""
        g = self.grab(timeout_ms)
        if g is None:
            return None, None
        block_id, ts, img = g
        count, gap = counter.add(block_id)
        return Frame(block_id, ts, count, img), gap
