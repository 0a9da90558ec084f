"""Does a calibrated rig (``RIG.json``) fit a recorded fillet pass?  Checked before an inspection.

A rig file whose cameras are swapped (A1 <-> B1, A1 <-> A2) or that comes from
another rig builds look-up tables that map every stripe row to the wrong height
and X-ray pixel: the inspection runs, finds nothing, and says nothing (bone
recall 1.0 -> 0.4 or 0.0 on the twin).  :func:`check_rig_fits` refuses such a
pairing with the reason, from what the recording itself shows:

* every camera of the recording is in the rig, with the same sensor (columns x
  rows, element pitch ``dx``/``dy``, ``ncx``/``nfx``) as the recording's rig
  description, and the X-ray detector has the recording's pixel count;
* on empty belt (ticks whose X-ray line is unobstructed) each camera's stripe
  lies on the belt, height 0: the stripe rows, unprojected through the camera the
  LUTs are built from (:func:`foodvision.xray.range.lut_cameras`), must give
  heights within :data:`BELT_HEIGHT_RMS_MM` RMS of 0.  On the twin the right
  camera gives 0.00 mm and any other camera of the rig 1.6-5.1 mm
  (``docs/reliability.md``, "Inputs").

Override with ``rig inspect --no-rig-check`` (e.g. a belt that is not the plane
the rig was calibrated on).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from foodvision.io.recording import decode_rows
from foodvision.io.sources import flat_field
from foodvision.xray.range import lut_cameras, read_rig_json

__all__ = ["check_rig_fits", "RigMismatchError", "BELT_HEIGHT_RMS_MM", "EMPTY_TRANSMISSION", "MIN_EMPTY_TICKS"]

logger = logging.getLogger(__name__)

#: Largest RMS height (mm) of the empty belt, seen through a camera's LUT camera, for the rig to fit.
BELT_HEIGHT_RMS_MM = 0.75
#: A tick is empty belt when 99 % of its X-ray pixels transmit more than this (flat-fielded).
EMPTY_TRANSMISSION = 0.9
#: Fewer empty-belt ticks than this: the stripe check is skipped (logged, and said in the report).
MIN_EMPTY_TICKS = 20
#: At most this many ticks are read for the check (evenly spaced over the pass).
MAX_SAMPLED_TICKS = 2000

_SENSOR_KEYS = ("width", "height", "dx", "dy", "ncx", "nfx")


class RigMismatchError(ValueError):
    """The rig file does not fit the recording (the message gives every reason found)."""


def check_rig_fits(seg: Any, rig_json: Any, *, tolerance_mm: float = BELT_HEIGHT_RMS_MM) -> dict[str, Any]:
    """Check that the calibrated rig ``rig_json`` is the rig that recorded ``seg``.

    Parameters
    ----------
    seg : ProfileSegment
        The fillet pass (:func:`foodvision.xray.source.open_fillet_pass`): its ``rig`` is the
        recording's public rig description.
    rig_json : path-like or dict
        ``RIG.json`` of ``rig calibrate`` (or the twin's ``truth.json``).
    tolerance_mm : float
        Largest RMS height (mm) of the empty belt through each camera.

    Returns
    -------
    dict
        ``ok`` (True), ``empty_ticks`` (used), ``tolerance_mm`` and, per camera,
        ``belt_height_rms_mm`` and ``columns`` (None when the stripe check was skipped for
        lack of empty belt; ``note`` says so).

    Raises
    ------
    RigMismatchError
        Naming each camera that does not fit and why (missing camera, sensor differs,
        stripe off the belt), with how to override.
    """
    if not (isinstance(tolerance_mm, (int, float)) and np.isfinite(tolerance_mm) and tolerance_mm > 0):
        raise ValueError(f"tolerance_mm must be a finite number > 0, got {tolerance_mm!r}")
    rig = read_rig_json(rig_json)
    public = seg.rig.get("ccds") if isinstance(getattr(seg, "rig", None), dict) else None
    public = public if isinstance(public, dict) else {}
    cams = lut_cameras(rig)
    specs = rig.get("ccd_laser_sheet") or rig["ccd"]
    reasons: list[str] = []
    prof = seg.profiles()
    for c in seg.cameras:
        if c not in cams:
            reasons.append(f"camera {c} of the recording is not in the rig file (it has {sorted(cams)})")
            continue
        cols = prof[c][0].shape[1]
        width = specs[c].get("width")
        if width is not None and int(width) != cols:
            reasons.append(f"camera {c}: the recording's stripe profiles have {cols} columns, the rig's sensor "
                           f"{width}")
        for k in _SENSOR_KEYS:
            a, b = public.get(c, {}).get(k), specs[c].get(k)
            if a is not None and b is not None and not np.isclose(float(a), float(b), rtol=1e-9, atol=0):
                reasons.append(f"camera {c}: sensor {k} is {b} in the rig file, {a} in the recording")
    n_pix = rig["xray"].get("n_pixels")
    if n_pix is not None and int(n_pix) != int(seg.n_pixels):
        reasons.append(f"X-ray detector: {n_pix} pixels in the rig file, {seg.n_pixels} in the recording")
    report: dict[str, Any] = {"ok": True, "tolerance_mm": float(tolerance_mm), "cameras": {}}
    if not reasons:
        ticks = np.unique(np.linspace(0, seg.n_ticks - 1, min(seg.n_ticks, MAX_SAMPLED_TICKS)).astype(np.intp))
        dark, bright = seg.xray_references()
        t = flat_field(np.asarray(seg.xray_lines()[ticks]), dark, bright)
        empty = ticks[np.percentile(t, 1, axis=1) > EMPTY_TRANSMISSION]
        report["empty_ticks"] = int(empty.size)
        if empty.size < MIN_EMPTY_TICKS:
            report["note"] = (f"only {empty.size} empty-belt ticks (< {MIN_EMPTY_TICKS}): the stripe rows were "
                              "not checked, only the sensors")
            logger.warning("rig check: %s", report["note"])
        for c in seg.cameras:
            if empty.size < MIN_EMPTY_TICKS:
                report["cameras"][c] = {"belt_height_rms_mm": None, "columns": 0}
                continue
            rows = decode_rows(np.asarray(prof[c][0][empty]), seg.scale, seg.missing)
            with np.errstate(all="ignore"):
                seen = np.isfinite(rows).mean(axis=0) >= 0.5
                med = np.nanmedian(np.where(seen[None], rows, 0.0), axis=0)
            col = np.flatnonzero(seen & np.isfinite(med))
            if col.size < max(10, rows.shape[1] // 4):
                reasons.append(f"camera {c}: the stripe is seen in only {col.size} of {rows.shape[1]} columns "
                               "on empty belt (camera blind, or not this camera's recording)")
                continue
            with np.errstate(all="ignore"):
                xy = cams[c].unproject_to_plane(np.column_stack([col.astype(np.float64), med[col]]))
            h = -xy[:, 1]
            h = h[np.isfinite(h)]
            rms = float(np.sqrt(np.mean(h ** 2))) if h.size else float("inf")
            report["cameras"][c] = {"belt_height_rms_mm": round(rms, 4), "columns": int(col.size)}
            if not rms <= tolerance_mm:
                reasons.append(f"camera {c}: its stripe on empty belt lies {rms:.2f} mm RMS off the belt through "
                               f"the rig's camera {c} (at most {tolerance_mm} mm): the rig's {c} is not the "
                               "camera that recorded it (cameras swapped, or a rig file from another rig or "
                               "calibration)")
    if reasons:
        raise RigMismatchError("the rig file does not fit the recording: " + "; ".join(reasons)
                               + ". Use the RIG.json calibrated on this line, or pass --no-rig-check to inspect "
                               "anyway")
    return report
