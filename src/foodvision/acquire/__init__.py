"""Frames from a real camera stack (GenICam), with block ids, timestamps and encoder counts.

* :class:`CameraSettings`: the GenICam features a line sets (size, pixel format, exposure,
  frame/line rate, trigger source), validated against the device's own limits;
* :class:`Frame` and :class:`FrameCounter`: what every acquired frame carries (block id,
  device timestamp, encoder count of its first line) and the detection of gaps;
* :class:`PylonCamera` (:mod:`foodvision.acquire.pylon`): the driver for Basler's pylon
  stack through ``pypylon``, whose wheel carries pylon's camera emulator;
* :class:`CameraBlockSource`: a camera as a stream of the sorter's line blocks.

See ``docs/camera-stack.md`` for the choice of stack and the encoder-count convention.
"""

from foodvision.acquire.frames import Frame, FrameCounter, Gap
from foodvision.acquire.settings import CameraConfigError, CameraSettings

__all__ = ["CameraConfigError", "CameraSettings", "Frame", "FrameCounter", "Gap", "CameraBlockSource",
           "PylonCamera", "list_cameras"]


def __getattr__(name):  # the driver and the source import the camera stack lazily
    if name in ("PylonCamera", "list_cameras"):
        from foodvision.acquire import pylon

        return getattr(pylon, name)
    if name == "CameraBlockSource":
        from foodvision.acquire.source import CameraBlockSource

        return CameraBlockSource
    raise AttributeError(name)
