"""The line configuration file: one TOML file describes a production line.

It names the line, its cameras and their GenICam settings, the encoder, the air-jet bank,
the PLC endpoint, the model and the output folder, so that a line is started with
``--line-config LINE.toml`` instead of a dozen options.  Validation (pydantic) happens
before anything is opened, and every error names the key and the file line::

    LINE.toml:14: cameras.main.width: Input should be greater than 0 (got -3)

See ``docs/line-config.md`` for a complete example and every key.
"""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

__all__ = ["CameraEntry", "LineConfigError", "LineFile", "load_line_config"]


class LineConfigError(ValueError):
    """A line configuration file that cannot be used; the message names the key and the file line."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CameraEntry(_Strict):
    """One camera of the line (``[cameras.<role>]``)."""

    uri: str = Field(description="Camera URI, e.g. pylon://21345678 or pylon://emulator")
    width: int = Field(gt=0, description="Width: pixels across the belt")
    lines_per_frame: int = Field(128, gt=0, description="Height: lines per frame")
    pixel_format: Literal["Mono8", "Mono12", "Mono16"] = "Mono8"
    exposure_us: float | None = Field(None, gt=0, allow_inf_nan=False)
    line_rate_hz: float | None = Field(None, gt=0, allow_inf_nan=False)
    trigger_source: str | None = "Line1"
    features: dict[str, Any] = Field(default_factory=dict, description="Further GenICam features, set verbatim")

    @field_validator("uri")
    @classmethod
    def _uri(cls, v: str) -> str:
        if not v.startswith("pylon://"):
            raise ValueError("must be a pylon:// URI (pylon://SERIAL or pylon://emulator)")
        return v

    def settings(self):
        """The :class:`foodvision.acquire.CameraSettings` of this entry."""
        from foodvision.acquire.settings import CameraSettings

        return CameraSettings(width=self.width, height=self.lines_per_frame, pixel_format=self.pixel_format,
                              exposure_us=self.exposure_us, line_rate_hz=self.line_rate_hz,
                              trigger_source=self.trigger_source, extra=dict(self.features))


class Encoder(_Strict):
    mm_per_count: float = Field(gt=0, allow_inf_nan=False, description="Belt travel per encoder count, mm")
    nominal_speed_m_s: float = Field(1.0, gt=0, allow_inf_nan=False)


class Nozzles(_Strict):
    count: int = Field(64, gt=0)
    distance_mm: float = Field(150.0, gt=0, allow_inf_nan=False, description="Camera line to nozzle line")
    valve_latency_ms: float = Field(10.0, ge=0, allow_inf_nan=False)


class Plc(_Strict):
    uri: str = Field(description="opc.tcp://HOST:PORT or modbus+tcp://HOST:PORT")
    options: dict[str, Any] = Field(default_factory=dict, description="Node ids or register layout")

    @field_validator("uri")
    @classmethod
    def _uri(cls, v: str) -> str:
        if not re.match(r"^(opc\.tcp|modbus\+tcp)://[^/:]+:\d+", v):
            raise ValueError("must be opc.tcp://HOST:PORT or modbus+tcp://HOST:PORT")
        return v


class LineSection(_Strict):
    id: str = Field(min_length=1, description="Line id, as it appears in records")
    kind: Literal["walnut", "poultry"]
    lot: str | None = None
    product_code: str | None = None


class LineFile(_Strict):
    """A whole line configuration file (see ``docs/line-config.md``)."""

    line: LineSection
    cameras: dict[str, CameraEntry] = Field(min_length=1)
    encoder: Encoder
    nozzles: Nozzles | None = None
    plc: Plc | None = None
    model: Path | None = None
    output: Path = Path("foodvision-runs")

    @field_validator("cameras")
    @classmethod
    def _roles(cls, v: dict[str, CameraEntry]) -> dict[str, CameraEntry]:
        bad = [r for r in v if not re.fullmatch(r"[A-Za-z0-9_-]+", r)]
        if bad:
            raise ValueError(f"camera roles must be names of letters, digits, '_' or '-', got {bad}")
        return v

    def camera(self, role: str | None = None) -> CameraEntry:
        """The camera of ``role`` (the only one if None)."""
        if role is None:
            if len(self.cameras) != 1:
                raise LineConfigError(f"the line has cameras {sorted(self.cameras)}: name a role")
            return next(iter(self.cameras.values()))
        try:
            return self.cameras[role]
        except KeyError:
            raise LineConfigError(f"no camera with role {role!r}; the file has {sorted(self.cameras)}") from None


def _line_of(text: str, loc: tuple[Any, ...]) -> int | None:
    """1-based line of the key at ``loc`` in a TOML text (its table header, then the key)."""
    lines = text.splitlines()
    keys = [str(k) for k in loc if not isinstance(k, int)]
    best = None
    for depth in range(len(keys), 0, -1):
        table, key = keys[:depth - 1], keys[depth - 1]
        start = 0
        if table:
            hdr = re.compile(r"^\s*\[\s*" + r"\s*\.\s*".join(re.escape(t) for t in table) + r"\s*\]\s*(#.*)?$")
            start = next((i for i, ln in enumerate(lines) if hdr.match(ln)), None)
            if start is None:
                continue
        kre = re.compile(r"^\s*" + re.escape(key) + r"\s*=")
        tre = re.compile(r"^\s*\[\s*" + r"\s*\.\s*".join(re.escape(t) for t in [*table, key]) + r"\s*\]")
        for i in range(start, len(lines)):
            if i > start and lines[i].lstrip().startswith("[") and table and not tre.match(lines[i]):
                break
            if kre.match(lines[i]) or tre.match(lines[i]):
                return i + 1
        if best is None and table:
            best = start + 1
    return best


def load_line_config(path: str | os.PathLike) -> LineFile:
    """Read and validate a line configuration file.

    Parameters
    ----------
    path : path-like
        A TOML file.

    Returns
    -------
    LineFile

    Raises
    ------
    LineConfigError
        Unreadable file, TOML syntax error, or invalid values: the message names the file,
        the line and the key, what was expected and what came.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise LineConfigError(f"{p}: cannot read the line configuration: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise LineConfigError(f"{p}: not valid TOML: {exc}") from None
    try:
        return LineFile.model_validate(data)
    except ValidationError as exc:
        msgs = []
        for e in exc.errors():
            loc = tuple(e["loc"])
            where = _line_of(text, loc)
            key = ".".join(str(k) for k in loc) or "(file)"
            got = e.get("input")
            got_s = "" if isinstance(got, dict) else f" (got {got!r})"
            msgs.append(f"{p}:{where or '?'}: {key}: {e['msg']}{got_s}")
        raise LineConfigError("\n".join(msgs)) from None
