"""GenICam settings of a line camera, validated against the device's own limits."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["CameraConfigError", "CameraSettings", "PIXEL_FORMATS", "check_feature"]

#: Grey pixel formats foodvision's pipelines accept (SFNC names).
PIXEL_FORMATS = ("Mono8", "Mono12", "Mono16")


class CameraConfigError(ValueError):
    """A camera setting the device cannot take; the message names the GenICam feature."""


@dataclass(frozen=True)
class CameraSettings:
    """The GenICam features foodvision sets on a line camera (SFNC names).

    Parameters
    ----------
    width : int
        ``Width``: pixels across the belt.
    height : int
        ``Height``: lines per frame (a line-scan camera's frame is a block of lines).
    pixel_format : {"Mono8", "Mono12", "Mono16"}
        ``PixelFormat``.
    exposure_us : float, optional
        ``ExposureTime`` (or ``ExposureTimeAbs``), microseconds.
    frame_rate_hz : float, optional
        ``AcquisitionFrameRate`` (or ``...Abs``) in free run, frames per second.
    line_rate_hz : float, optional
        ``AcquisitionLineRate`` (line-scan cameras), lines per second.
    trigger_source : str, optional
        ``TriggerSource`` of the frame-start trigger (``"Software"``, ``"Line1"`` for the
        encoder...); ``None`` for free run (``TriggerMode`` Off).
    offset_x : int
        ``OffsetX``.
    extra : dict
        Further features set verbatim, ``{name: value}``, validated the same way.
    """

    width: int
    height: int
    pixel_format: str = "Mono8"
    exposure_us: float | None = None
    frame_rate_hz: float | None = None
    line_rate_hz: float | None = None
    trigger_source: str | None = None
    offset_x: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise CameraConfigError(f"{name}: expected a positive integer, got {v!r}")
        if isinstance(self.offset_x, bool) or not isinstance(self.offset_x, int) or self.offset_x < 0:
            raise CameraConfigError(f"offset_x: expected a non-negative integer, got {self.offset_x!r}")
        if self.pixel_format not in PIXEL_FORMATS:
            raise CameraConfigError(f"pixel_format: expected one of {', '.join(PIXEL_FORMATS)}, "
                                    f"got {self.pixel_format!r}")
        for name in ("exposure_us", "frame_rate_hz", "line_rate_hz"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                      and math.isfinite(v) and v > 0):
                raise CameraConfigError(f"{name}: expected a finite number > 0 or None, got {v!r}")
        if not isinstance(self.extra, dict):
            raise CameraConfigError(f"extra: expected a dict of GenICam feature values, got {type(self.extra)}")

    @property
    def bits(self) -> int:
        """Significant bits per pixel of the pixel format."""
        return {"Mono8": 8, "Mono12": 12, "Mono16": 16}[self.pixel_format]

    def features(self, names: set[str]) -> list[tuple[str, Any]]:
        """``(feature, value)`` pairs in the order a device wants them set.

        Parameters
        ----------
        names : set of str
            Features the device has; of alternative names (``ExposureTime`` /
            ``ExposureTimeAbs``), each present one is set.
        """
        out: list[tuple[str, Any]] = [("PixelFormat", self.pixel_format), ("Width", self.width),
                                      ("Height", self.height), ("OffsetX", self.offset_x)]
        # of alternative names (SFNC ``ExposureTime``, GigE Vision 1.x ``ExposureTimeAbs``) every one the
        # device has is set: some devices (pylon's emulator among them) keep both and time with the old one
        def every(*alts: str) -> list[str]:
            present = [a for a in alts if a in names]
            return present or [alts[0]]

        if self.exposure_us is not None:
            out += [(n, float(self.exposure_us)) for n in every("ExposureTime", "ExposureTimeAbs")]
        if self.frame_rate_hz is not None:
            if "AcquisitionFrameRateEnable" in names:
                out.append(("AcquisitionFrameRateEnable", True))
            out += [(n, float(self.frame_rate_hz)) for n in every("AcquisitionFrameRate", "AcquisitionFrameRateAbs")]
        if self.line_rate_hz is not None:
            out += [(n, float(self.line_rate_hz)) for n in every("AcquisitionLineRate", "AcquisitionLineRateAbs")]
        if self.trigger_source is None:
            out.append(("TriggerMode", "Off"))
        else:
            out += [("TriggerSelector", "FrameStart"), ("TriggerMode", "On"), ("TriggerSource", self.trigger_source)]
        out += list(self.extra.items())
        return [(k, v) for k, v in out if k]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def check_feature(name: str, value: Any, kind: str, *, minimum: Any = None, maximum: Any = None, inc: Any = None,
                  symbols: tuple[str, ...] = ()) -> None:
    """Check ``value`` against a GenICam feature's limits; raise :class:`CameraConfigError` naming it.

    Parameters
    ----------
    name : str
        Feature name.
    value
        Value to set.
    kind : {"int", "float", "enum", "bool", "str"}
    minimum, maximum, inc
        The device's bounds and increment (numbers).
    symbols : tuple of str
        The enumeration's available entries.
    """
    if kind == "enum":
        if str(value) not in symbols:
            raise CameraConfigError(f"{name}: the device offers {', '.join(symbols) or 'no entries'}, got {value!r}")
        return
    if kind in ("int", "float"):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise CameraConfigError(f"{name}: expected a number, got {value!r}") from None
        if kind == "int" and v != int(v):
            raise CameraConfigError(f"{name}: expected an integer, got {value!r}")
        if (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
            raise CameraConfigError(f"{name}: the device accepts {minimum:g}..{maximum:g}, got {value!r}")
        if kind == "int" and inc and (int(v) - int(minimum or 0)) % int(inc):
            raise CameraConfigError(f"{name}: the device accepts {minimum:g}..{maximum:g} in steps of {inc}, "
                                    f"got {value!r}")
