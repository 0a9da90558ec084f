"""Self-describing calibration files: one JSON object per camera.

Layout (``format_version`` 1)::

    {
      "format": "foodvision.calibration", "format_version": 1,
      "kind": "tsai" | "linescan", "name": "A1" | null,
      "created_utc": "...", "software": "foodvision 0.1.0",
      "units": {...}, "frames": {"from": "world", "to": "cam" | "xray", ...},
      "sensor": {"dx", "dy", "ncx", "nfx", "sx"}          (tsai only)
      "parameters": {...}        TsaiCamera.to_dict() / LineScanCamera.to_dict()
      "std": {...} | null        parameter standard deviations
      "covariance": {"names": [...], "matrix": [[...]]} | null
      "errors": {"px": {"mean", "rms", "std", "max", "n"}, "mm": {...}} | null
      "input_hash": "sha256:..." | null,  "warnings": [...],  "extra": {...}
    }

Writes are atomic and never overwrite an existing file unless asked
(:mod:`foodvision.io.atomic`).  Loading validates the whole object and
raises :class:`CalibrationFileError` listing every problem with its key.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from foodvision import __version__
from foodvision.io.atomic import atomic_write_json
from foodvision.io.jsonfile import to_jsonable

__all__ = ["FORMAT", "FORMAT_VERSION", "CalibrationFileError", "CalibrationRecord", "calibration_to_dict",
           "calibration_from_dict", "validate_calibration", "save_calibration", "load_calibration"]

FORMAT = "foodvision.calibration"
FORMAT_VERSION = 1

_UNITS = {
    "length": "mm", "angle": "rad", "f_tsai": "mm", "kappa1": "1/mm^2",
    "pixel": "px, (col, row), origin at the centre of the top-left pixel, row down",
    "f_linescan": "detector px", "u0": "detector px",
}
_FRAMES = {
    "tsai": {"from": "world", "to": "cam", "R": "R_cam_world", "T": "t_cam_world (mm)",
             "plane": "calibration plane Z_w = 0 (laser plane)"},
    "linescan": {"from": "world", "to": "xray", "plane": "X-ray beam plane Z_w = 0, Y_w down, belt at Y_w = 0",
                 "source": "focal spot -R^T t"},
}
_REQUIRED = {
    "tsai": ("f", "kappa1", "R", "T", "cx", "cy", "dx", "dy", "ncx", "nfx", "sx"),
    "linescan": ("f", "u0", "theta", "tx", "ty", "pixel_mm"),
}


class CalibrationFileError(ValueError):
    """A calibration file (or dict) does not fit the format; the message lists every problem."""


@dataclass
class CalibrationRecord:
    """A loaded calibration.

    Attributes
    ----------
    kind : {"tsai", "linescan"}
    camera : TsaiCamera or LineScanCamera
    name : str or None
    std : dict or None
    covariance : ndarray or None
    covariance_names : list of str or None
    errors : dict or None
    input_hash : str or None
    warnings : list of str
    extra : dict
    meta : dict
        format, format_version, created_utc, software, units, frames.
    """

    kind: str
    camera: Any
    name: str | None = None
    std: dict | None = None
    covariance: np.ndarray | None = None
    covariance_names: list | None = None
    errors: dict | None = None
    input_hash: str | None = None
    warnings: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)


def calibration_to_dict(calibration: Any, *, name: str | None = None, extra: dict | None = None) -> dict:
    """The file object for a calibration result or a bare camera.

    Parameters
    ----------
    calibration : TsaiCalibration, LineScanCalibration, TsaiCamera or LineScanCamera
        A bare camera is saved without std, covariance or errors.
    name : str, optional
        Camera name (e.g. ``"A1"``, ``"xray"``).
    extra : dict, optional
        Free JSON-able metadata (e.g. the frame index a camera was calibrated from).
    """
    from foodvision.camera import LineScanCalibration, LineScanCamera, TsaiCalibration, TsaiCamera

    if isinstance(calibration, (TsaiCalibration, LineScanCalibration)):
        cam = calibration.camera
        std = calibration.std
        cov = {"names": list(calibration.param_names), "matrix": calibration.covariance}
        errors = calibration.errors
        ihash = calibration.input_hash
        warns = list(calibration.warnings)
    elif isinstance(calibration, (TsaiCamera, LineScanCamera)):
        cam, std, cov, errors, ihash, warns = calibration, None, None, None, None, []
    else:
        raise TypeError("calibration must be a TsaiCalibration, LineScanCalibration, TsaiCamera or "
                        f"LineScanCamera, got {type(calibration).__name__}")
    kind = "tsai" if isinstance(cam, TsaiCamera) else "linescan"
    d = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind, "name": name,
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "software": f"foodvision {__version__}",
        "units": dict(_UNITS), "frames": dict(_FRAMES[kind]),
    }
    if kind == "tsai":
        d["sensor"] = cam.sensor.to_dict()
    d.update({"parameters": cam.to_dict(), "std": std, "covariance": cov, "errors": errors,
              "input_hash": ihash, "warnings": warns, "extra": dict(extra or {})})
    return to_jsonable(d)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate_calibration(d: Any, *, source: str = "calibration") -> None:
    """Check a calibration object; raise :class:`CalibrationFileError` listing every problem.

    Parameters
    ----------
    d : object
        The parsed JSON.
    source : str
        Name used in the message (e.g. the file path).
    """
    problems: list[str] = []
    if not isinstance(d, dict):
        raise CalibrationFileError(f"{source}: expected a JSON object, got {type(d).__name__}")
    if d.get("format") != FORMAT:
        problems.append(f"'format' must be {FORMAT!r}, got {d.get('format')!r} (not a foodvision calibration file?)")
    ver = d.get("format_version")
    if not isinstance(ver, int) or isinstance(ver, bool):
        problems.append(f"'format_version' must be an integer, got {ver!r}")
    elif ver > FORMAT_VERSION or ver < 1:
        problems.append(f"'format_version' {ver} is not supported (this foodvision reads 1..{FORMAT_VERSION}); "
                        "upgrade foodvision")
    kind = d.get("kind")
    if kind not in _REQUIRED:
        problems.append(f"'kind' must be 'tsai' or 'linescan', got {kind!r}")
    for key in ("units", "frames"):
        if not isinstance(d.get(key), dict):
            problems.append(f"'{key}' must be an object, got {type(d.get(key)).__name__}")
    params = d.get("parameters")
    if not isinstance(params, dict):
        problems.append(f"'parameters' must be an object, got {type(params).__name__}")
    elif kind in _REQUIRED:
        for k in _REQUIRED[kind]:
            if k not in params:
                problems.append(f"'parameters.{k}' is missing")
            elif k in ("R", "T"):
                shape = (3, 3) if k == "R" else (3,)
                try:
                    arr = np.asarray(params[k], dtype=float)
                    if arr.shape != shape or not np.all(np.isfinite(arr)):
                        problems.append(f"'parameters.{k}' must be a finite array of shape {shape}, got "
                                        f"shape {arr.shape}")
                except (TypeError, ValueError):
                    problems.append(f"'parameters.{k}' must be numeric, got {params[k]!r}")
            elif not _is_num(params[k]):
                problems.append(f"'parameters.{k}' must be a finite number, got {params[k]!r}")
        if kind == "tsai" and isinstance(d.get("sensor"), dict):
            for k in ("dx", "dy", "ncx", "nfx", "sx"):
                if k in params and d["sensor"].get(k) != params[k]:
                    problems.append(f"'sensor.{k}' ({d['sensor'].get(k)!r}) disagrees with 'parameters.{k}' "
                                    f"({params[k]!r})")
        elif kind == "tsai":
            problems.append("'sensor' must be an object with dx, dy, ncx, nfx, sx")
    std = d.get("std")
    if std is not None:
        if not isinstance(std, dict):
            problems.append(f"'std' must be an object or null, got {type(std).__name__}")
        else:
            for k, v in std.items():
                if v is not None and (not _is_num(v) or v < 0):
                    problems.append(f"'std.{k}' must be a number >= 0 (or null), got {v!r}")
    cov = d.get("covariance")
    if cov is not None:
        if not isinstance(cov, dict) or "names" not in cov or "matrix" not in cov:
            problems.append("'covariance' must be null or an object with 'names' and 'matrix'")
        else:
            try:
                m = np.asarray(cov["matrix"], dtype=float)
                p = len(cov["names"])
                if m.shape != (p, p):
                    problems.append(f"'covariance.matrix' must be {p} x {p} (one row per name), got {m.shape}")
                elif not np.allclose(m, m.T, rtol=1e-9, atol=0):
                    problems.append("'covariance.matrix' must be symmetric")
            except (TypeError, ValueError):
                problems.append("'covariance.matrix' must be a numeric matrix (null entries are not allowed)")
    err = d.get("errors")
    if err is not None:
        if not isinstance(err, dict):
            problems.append(f"'errors' must be an object or null, got {type(err).__name__}")
        else:
            for unit in ("px", "mm"):
                e = err.get(unit)
                if not isinstance(e, dict):
                    problems.append(f"'errors.{unit}' must be an object with mean, rms, std, max")
                    continue
                for k in ("mean", "rms", "std", "max"):
                    if not _is_num(e.get(k)) or e.get(k) < 0:
                        problems.append(f"'errors.{unit}.{k}' must be a number >= 0, got {e.get(k)!r}")
    ih = d.get("input_hash")
    if ih is not None and not (isinstance(ih, str) and ih.startswith("sha256:") and len(ih) == 71):
        problems.append(f"'input_hash' must be null or 'sha256:<64 hex digits>', got {ih!r}")
    if not isinstance(d.get("warnings", []), list):
        problems.append("'warnings' must be a list of strings")
    if problems:
        raise CalibrationFileError(f"{source}: {len(problems)} problem(s):\n  - " + "\n  - ".join(problems))


def calibration_from_dict(d: Any, *, source: str = "calibration") -> CalibrationRecord:
    """Validate a calibration object and build its camera."""
    from foodvision.camera import LineScanCamera, TsaiCamera

    validate_calibration(d, source=source)
    try:
        cam = (TsaiCamera if d["kind"] == "tsai" else LineScanCamera).from_dict(d["parameters"])
    except (ValueError, TypeError, KeyError) as exc:
        raise CalibrationFileError(f"{source}: 'parameters' do not make a valid camera: {exc}") from None
    cov = d.get("covariance")
    return CalibrationRecord(
        kind=d["kind"], camera=cam, name=d.get("name"), std=d.get("std"),
        covariance=None if cov is None else np.asarray(cov["matrix"], dtype=float),
        covariance_names=None if cov is None else list(cov["names"]), errors=d.get("errors"),
        input_hash=d.get("input_hash"), warnings=list(d.get("warnings", [])), extra=dict(d.get("extra") or {}),
        meta={k: d.get(k) for k in ("format", "format_version", "created_utc", "software", "units", "frames")})


def save_calibration(path: str | os.PathLike, calibration: Any, *, name: str | None = None,
                     extra: dict | None = None, overwrite: bool = False) -> Path:
    """Write a calibration as one self-describing JSON file, atomically.

    Parameters
    ----------
    path : path-like
        Destination; an existing file is an error unless ``overwrite=True``.
    calibration : TsaiCalibration, LineScanCalibration, TsaiCamera or LineScanCamera
    name, extra : see :func:`calibration_to_dict`.
    overwrite : bool

    Returns
    -------
    Path
    """
    d = calibration_to_dict(calibration, name=name, extra=extra)
    validate_calibration(d, source=str(path))
    return atomic_write_json(path, d, overwrite=overwrite)


def load_calibration(path: str | os.PathLike) -> CalibrationRecord:
    """Read and validate a calibration file.

    Raises
    ------
    FileNotFoundError
        No such file.
    CalibrationFileError
        Not JSON, or not a valid calibration (the message lists every problem).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file '{path}' does not exist")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CalibrationFileError(f"{path}: not a JSON file ({exc})") from None
    return calibration_from_dict(d, source=str(path))
