"""Semi-automatic calibration of the rig from one pass of the calibration model (4.5-4.6).

:func:`calibrate_rig` takes any source (a recording or the live twin) and

1. finds the model's back and front faces in the X-ray image and selects each
   CCD's calibration frame (A cameras: front face; B cameras: back face);
2. detects and matches the dots in each selected frame, calibrates the CCD
   (Tsai, pixel re-projection objective), rejects outliers (one at a time,
   beyond ``outlier_threshold`` robust sigmas) and reports them;
3. locates the pin shadows on the detector and calibrates the X-ray camera
   (the shadow-to-pin order is fixed by trying both detector orientations);
4. checks CCD against X-ray on the pins every CCD sees (section 4.6.3): pin
   end pixel -> laser plane (CCD) -> detector coordinate (X-ray) versus the
   extracted shadow;
5. estimates the laser-sheet / fan-beam misalignment (chapter 7) from the
   laser stripe on the belt and the model's top next to the calibration
   frames (:mod:`foodvision.rig.coplanarity`).

Each CCD is solved in the frame of its face (Z_w = 0 on the face).  When the
face stood between two encoder ticks (its sub-tick crossing in the X-ray
image differs from the frame's tick) the camera is moved by that distance
into the beam frame (:func:`~foodvision.rig.coplanarity.shift_camera_z`):
``RIG.json`` ``ccd`` holds these beam-frame cameras.  ``ccd_laser_sheet``
holds, per CCD, the equivalent camera whose plane Z_w = 0 is the estimated
laser sheet (:func:`~foodvision.rig.coplanarity.sheet_camera`); the LUTs in
``RIG.luts.npz`` are built from those, so they are corrected for the
misalignment, with a ``tick_offset`` table for the registration delay.

The result saves as one JSON (``RIG.json``) whose ``ccd`` / ``xray`` blocks
have the schema of ``truth.json`` written by the twin.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from foodvision._progress import Progress, report
from foodvision.camera import (
    CalibrationError,
    LineScanCalibration,
    LineScanCamera,
    SensorConstants,
    TsaiCalibration,
    TsaiCamera,
    build_ccd_xray_luts,
    calibrate_linescan,
    calibrate_tsai,
    error_statistics,
)
from foodvision.camera.stats import find_outliers
from foodvision.camera.tsai_select import select_tsai_model
from foodvision.io.atomic import atomic_write_json, atomic_write_npz
from foodvision.io.jsonfile import read_json
from foodvision.io.sources import Source
from foodvision.rig.coplanarity import estimate_coplanarity, sheet_camera, shift_camera_z
from foodvision.rig.dots import GridMatch, detect_dots, match_grid
from foodvision.rig.uncertainty import mapping_uncertainty
from foodvision.rig.xray_features import FaceTicks, PinShadows, find_faces, find_pin_shadows, select_frames

__all__ = ["RigCalibration", "RigCalibrationError", "RigCalibrationWarning", "calibrate_rig", "load_rig_calibration",
           "RIG_CAL_FORMAT", "calibrate_ccd_from_frame"]

logger = logging.getLogger(__name__)

RIG_CAL_FORMAT = "foodvision-rig-calibration"
RIG_CAL_VERSION = 1


class RigCalibrationError(RuntimeError):
    """The rig cannot be calibrated from this source (names camera and frame)."""


class RigCalibrationWarning(UserWarning):
    """A step of the rig calibration could not be done as specified; the calibration goes on without it.

    Raised through :func:`warnings.warn` by :func:`calibrate_rig` (e.g. the laser-sheet misalignment
    could not be estimated: the LUTs then assume the coplanar sheet); the same text is kept in
    :attr:`RigCalibration.notes` (``RIG.json`` ``notes``, the report).
    """


@dataclass
class CcdResult:
    """One CCD's calibration: the frame used, the match, the solve, the outliers dropped."""

    name: str
    tick: int
    match: GridMatch
    calibration: TsaiCalibration
    used: np.ndarray  # indices into match.pixels kept
    dropped: list[dict]
    blobs_found: int


@dataclass
class RigCalibration:
    """Everything :func:`calibrate_rig` found.

    Attributes
    ----------
    ccd : dict[str, CcdResult]
    xray : LineScanCalibration
    faces : FaceTicks
    frames : dict[str, int]
        The selected calibration frame (tick) of each CCD.
    shadows : PinShadows
    shadow_pin : ndarray, shape (P,)
        Pin index of each shadow.
    xray_dropped : list of dict
        Pins rejected as outliers of the X-ray calibration.
    combined : dict[str, dict]
        Per camera: ``pin_ids``, ``u_extracted``, ``u_estimated`` (detector px).
    errors : dict
        Tables 4.1-4.3: ``{A1, A2, B1, B2, xray, combined: {"px": {...}, "mm": {...}}}``.
    combined_by_camera : dict
        Table 4.3 per CCD: the combined check on the pins that camera sees, same layout as ``errors``.
    coplanarity : dict or None
        Laser sheet vs fan beam (chapter 7), see :mod:`foodvision.rig.coplanarity`.
    frame_offset_mm : dict
        Per CCD, how far its face was from the beam plane in its calibration frame (0 when on a tick);
        compensated in :attr:`beam_cameras`.
    beam_cameras : dict[str, TsaiCamera]
        Per CCD, the calibrated camera moved from its face's frame into the beam frame.
    sheet_cameras : dict[str, TsaiCamera]
        Per CCD, the beam-frame camera whose plane Z_w = 0 is the estimated laser sheet (equal to the
        beam-frame camera when the sheet was not estimated); the LUTs are built from these.
    uncertainty : dict
        Per CCD, the first-order standard deviation of the CCD-to-X-ray mapping over the belt region
        (:func:`foodvision.rig.uncertainty.mapping_uncertainty`).
    seconds : float
    """

    ccd: dict[str, CcdResult]
    xray: LineScanCalibration
    faces: FaceTicks
    frames: dict[str, int]
    shadows: PinShadows
    shadow_pin: np.ndarray
    xray_dropped: list[dict]
    combined: dict[str, dict]
    errors: dict[str, dict]
    rig_public: dict[str, Any]
    coplanarity: dict | None = None
    frame_offset_mm: dict = field(default_factory=dict)
    uncertainty: dict = field(default_factory=dict)
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    beam_cameras: dict = field(default_factory=dict)
    sheet_cameras: dict = field(default_factory=dict)
    frame_offset_compensated: bool = True
    combined_by_camera: dict = field(default_factory=dict)

    def cameras(self) -> dict[str, TsaiCamera]:
        """The calibrated CCD cameras in the beam frame (laser plane assumed Z_w = 0)."""
        return {n: self.beam_cameras.get(n, r.calibration.camera) for n, r in self.ccd.items()}

    def laser_sheet(self) -> dict[str, Any]:
        """The laser-sheet correction applied to ``ccd_laser_sheet`` and the LUTs (``RIG.json`` ``laser_sheet``)."""
        cp = self.coplanarity
        applied = bool(cp) and "error" not in cp
        plane = {k: float(cp[k]) if applied else 0.0 for k in ("offset_mm", "tilt_x", "tilt_y")}
        plane.update({"applied": applied, "model": "Z_w = offset_mm + tan(tilt_y) X_w + tan(tilt_x) Y_w",
                      "tick_offset": "-(offset_mm + tan(tilt_y) X_w + tan(tilt_x) Y_w) / pitch_mm: the X-ray "
                                     "line that sees a stripe point comes this many ticks after its CCD frame"})
        return plane

    def to_dict(self) -> dict[str, Any]:
        """The ``RIG.json`` object (``ccd`` and ``xray`` share the schema of ``truth.json``)."""
        ccd, sheet = {}, {}
        beam = self.cameras()
        for n, r in self.ccd.items():
            d = r.calibration.to_dict()
            d.update(beam[n].to_dict())
            size = {"width": int(self.rig_public["ccds"][n]["width"]),
                    "height": int(self.rig_public["ccds"][n]["height"])}
            sheet[n] = {**self.sheet_cameras.get(n, beam[n]).to_dict(), **size}
            d.update({"width": int(self.rig_public["ccds"][n]["width"]),
                      "height": int(self.rig_public["ccds"][n]["height"]), "frame_tick": r.tick,
                      "face": self.rig_public["ccds"][n]["face"], "n_dots": int(len(r.used)),
                      "outliers_dropped": r.dropped})
            ccd[n] = d
        xr = self.xray.to_dict()
        xr["n_pixels"] = int(self.rig_public["xray"]["n_pixels"])
        xr["outliers_dropped"] = self.xray_dropped
        return {"format": RIG_CAL_FORMAT, "format_version": RIG_CAL_VERSION, "units": {"length": "mm",
                "angle": "rad", "ccd_pixel": "px", "detector": "px"}, "frames": dict(self.frames),
                "faces": {"back_tick": self.faces.back, "front_tick": self.faces.front},
                "frame_offset_mm": dict(self.frame_offset_mm),
                "frame_offset_compensated": self.frame_offset_compensated,
                "mapping_uncertainty": dict(self.uncertainty),
                "ccd": ccd, "xray": xr, "errors": self.errors, "combined_by_camera": self.combined_by_camera,
                "coplanarity": self.coplanarity,
                "laser_sheet": self.laser_sheet(), "ccd_laser_sheet": sheet,
                "pitch_mm": float(self.rig_public["pitch_mm"]),
                "belt_x_range": list(self.rig_public.get("belt_x_range", [-150.0, 150.0])),
                "belt_height_range": float(self.rig_public.get("belt_height_range", 60.0)),
                "combined": {n: {k: np.asarray(v).tolist() for k, v in c.items()} for n, c in self.combined.items()},
                "seconds": self.seconds, "notes": self.notes}

    def save(self, path: str | os.PathLike, *, overwrite: bool = False, luts: bool = True) -> Path:
        """Write ``RIG.json`` atomically, and with ``luts`` its look-up tables ``RIG.luts.npz``.

        The tables, per camera: ``<cam>_position``, ``_path``, ``_height``, ``_x_w``
        (:class:`foodvision.camera.CcdXrayLuts` of the image shape, float32; built from the laser-sheet
        cameras, so corrected for a misaligned sheet) and ``_tick_offset`` (ticks from a CCD frame to the
        X-ray line that sees the pixel's point; 0 for a sheet in the beam plane).

        Parameters
        ----------
        path : path-like
            ``RIG.json``; the tables go to the same stem with suffix ``.luts.npz``.
        overwrite : bool
            Replace existing files (otherwise :class:`FileExistsError`).
        luts : bool
            Also write the tables.

        Returns
        -------
        pathlib.Path
            The path of ``RIG.json``.
        """
        path = Path(path)
        d = self.to_dict()
        d["input_hash"] = hashlib.sha256(json.dumps({k: d[k] for k in ("ccd", "xray")}, sort_keys=True,
                                                    default=str).encode()).hexdigest()
        if luts:
            lut_path = path.with_suffix(".luts.npz")
            xr = self.xray.camera
            arrays = {}
            hr = (0.0, float(self.rig_public.get("belt_height_range", 60.0)))
            xrng = tuple(self.rig_public.get("belt_x_range", [-150.0, 150.0]))
            plane = self.laser_sheet()
            a, b = np.tan(plane["tilt_y"]), np.tan(plane["tilt_x"])
            pitch = float(self.rig_public["pitch_mm"])
            beam = self.cameras()
            for n in self.ccd:
                c = self.rig_public["ccds"][n]
                L = build_ccd_xray_luts(self.sheet_cameras.get(n, beam[n]), xr,
                                        image_shape=(c["height"], c["width"]), height_range_mm=hr, x_range_mm=xrng)
                for k, v in L.to_arrays().items():
                    arrays[f"{n}_{k}"] = v
                z = plane["offset_mm"] + a * L.x_w.astype(np.float64) - b * L.height.astype(np.float64)
                arrays[f"{n}_tick_offset"] = (-z / pitch).astype(np.float32)
            atomic_write_npz(lut_path, arrays, overwrite=overwrite)
            d["luts"] = lut_path.name
        return atomic_write_json(path, d, overwrite=overwrite)


def load_rig_calibration(path: str | os.PathLike) -> tuple[dict[str, TsaiCamera], LineScanCamera, dict]:
    """Read ``RIG.json`` (or ``truth.json``): the four CCD cameras, the X-ray camera and the raw dict.

    Raises
    ------
    ValueError
        Naming what is missing or malformed.
    """
    path = Path(path)
    d = read_json(path, "rig calibration")
    for k in ("ccd", "xray"):
        if k not in d:
            raise ValueError(f"'{path}' lacks '{k}': not a RIG.json / truth.json")
    try:
        ccd = {n: TsaiCamera.from_dict(c) for n, c in d["ccd"].items()}
        xray = LineScanCamera.from_dict(d["xray"])
    except (KeyError, ValueError, TypeError) as exc:
        raise ValueError(f"'{path}': {exc}") from None
    return ccd, xray, d


def _sensor(pub: dict) -> SensorConstants:
    return SensorConstants(dx=pub["dx"], dy=pub["dy"], ncx=pub["ncx"], nfx=pub["nfx"], sx=pub.get("sx", 1.0))


def calibrate_ccd_from_frame(frame: np.ndarray, model: dict, pub: dict, *, name: str = "?", tick: int = -1,
                             outlier_threshold: float = 3.5, max_outlier_fraction: float = 0.1,
                             min_dots: int = 12, select_model: bool = True) -> CcdResult:
    """Detect, match and calibrate one CCD from its calibration frame, rejecting outliers.

    Parameters
    ----------
    frame : ndarray (H, W) uint8
    model : dict
        The calibration model's design.
    pub : dict
        The camera's public description (sensor constants, ``cx0``, ``cy0``).
    name, tick : str, int
        Named in errors and reports.
    outlier_threshold : float
        Robust sigmas beyond which the worst point is dropped and the camera re-solved.
    max_outlier_fraction : float
        At most this fraction of the dots may be dropped.
    select_model : bool, default True
        After the outliers, choose between the full Tsai model and reduced ones
        (:func:`foodvision.camera.tsai_select.select_tsai_model`).

    Returns
    -------
    CcdResult
    """
    blobs = detect_dots(frame)
    match = match_grid(blobs, model, camera=name, tick=tick, min_dots=min_dots)
    world = np.column_stack([match.model_xy, np.zeros(len(match.model_xy))])
    sensor = _sensor(pub)
    keep = np.arange(len(world))
    dropped: list[dict] = []
    where = f"camera {name}, frame (tick) {tick}"
    while True:
        try:
            cal = calibrate_tsai(world[keep], match.pixels[keep], sensor, pub["cx0"], pub["cy0"],
                                 image_size=(int(pub["width"]), int(pub["height"])) if "width" in pub else None)
        except CalibrationError as exc:
            raise RigCalibrationError(f"{where}: {exc}") from None
        out, sigma = find_outliers(cal.distances_px, 2, outlier_threshold)
        if not out or len(dropped) + 1 > max_outlier_fraction * len(world):
            break
        worst = int(np.argmax(cal.distances_px))
        k = int(keep[worst])
        dropped.append({"camera": name, "tick": tick, "dot": [int(v) for v in match.ids[k]],
                        "pixel": match.pixels[k].tolist(), "residual_px": float(cal.distances_px[worst]),
                        "robust_sigma_px": float(sigma)})
        keep = np.delete(keep, worst)
    if select_model:
        cal = select_tsai_model(world[keep], match.pixels[keep], sensor, pub["cx0"], pub["cy0"],
                                image_size=(int(pub["width"]), int(pub["height"])) if "width" in pub else None)
    return CcdResult(name=name, tick=tick, match=match, calibration=cal, used=keep, dropped=dropped,
                     blobs_found=int(len(blobs.xy)))


def _calibrate_xray(pins_xy: np.ndarray, shadows: PinShadows, pixel_mm: float, threshold: float
                    ) -> tuple[LineScanCalibration, np.ndarray, list[dict], np.ndarray]:
    order = np.argsort(pins_xy[:, 0])
    best = None
    for cand in (order, order[::-1]):
        try:
            cal = calibrate_linescan(pins_xy[cand], shadows.u, pixel_mm=pixel_mm)
        except CalibrationError:
            continue
        if best is None or cal.errors["px"]["rms"] < best[0].errors["px"]["rms"]:
            best = (cal, cand)
    if best is None:
        raise RigCalibrationError("X-ray camera: no calibration fits the pin shadows in either detector orientation")
    cal, shadow_pin = best
    keep = np.arange(len(shadow_pin))
    dropped: list[dict] = []
    while len(keep) > 8:
        out, sigma = find_outliers(np.abs(cal.residuals_px), 1, threshold)
        if not out:
            break
        worst = int(np.argmax(np.abs(cal.residuals_px)))
        dropped.append({"camera": "xray", "pin": int(shadow_pin[keep[worst]]), "u": float(shadows.u[keep[worst]]),
                        "residual_px": float(cal.residuals_px[worst]), "robust_sigma_px": float(sigma)})
        keep = np.delete(keep, worst)
        cal = calibrate_linescan(pins_xy[shadow_pin[keep]], shadows.u[keep], pixel_mm=pixel_mm)
    return cal, shadow_pin, dropped, keep


def calibrate_rig(source, *, frames: dict[str, int] | None = None, outlier_threshold: float = 3.5,
                  progress: Progress | None = None, coplanarity: bool = True,
                  compensate_frame_offset: bool = True) -> RigCalibration:
    """Calibrate the four CCDs and the X-ray camera from a calibration pass.

    Parameters
    ----------
    source : Source
        A :class:`foodvision.io.sources.Source` (recording or live twin) whose
        ``calibration_model`` is the model's design.
    frames : dict, optional
        Override the automatically selected calibration frame of some cameras
        (for experiments; the default selects them from the X-ray image).
    outlier_threshold : float
        Robust sigmas for outlier rejection (CCD dots and X-ray pins).
    progress : callable(done, total), optional
        Called after each step with the steps done and the number of steps (faces, each CCD, X-ray
        camera, combined check, laser sheet), the protocol of :mod:`foodvision._progress`.  What each
        step found is logged at INFO by the ``foodvision.rig.calibrate`` logger (``foodvision -v``).
    coplanarity : bool
        Estimate the laser-sheet misalignment (chapter 7).
    compensate_frame_offset : bool
        Move each CCD from its face's frame into the beam frame by the face's distance from the beam plane in
        the calibration frame (from the X-ray face crossing).  False is the text's method: the face in the
        selected frame is taken as the laser plane.

    Returns
    -------
    RigCalibration

    Raises
    ------
    FaceDetectionError, PinShadowError, DotMatchError, MissingFrameError, RigCalibrationError
        Each naming the camera and frame (tick) concerned.

    Warns
    -----
    RigCalibrationWarning
        When the laser-sheet misalignment cannot be estimated (``coplanarity``); the calibration is
        returned without it.

    References
    ----------
    *Machine Vision Technology for Food Quality and Safety Inspections* (dissertation), sections 4.5-4.6
    (figs. 4.11-4.12, tables 4.1-4.3).
    """
    if not isinstance(source, Source):
        raise TypeError(f"source must implement foodvision.io.sources.Source (rig, calibration_model, ticks, "
                        f"xray_lines(), xray_references(), ccd_frame()), got {type(source).__name__}; open a "
                        "recording with foodvision.io.sources.open_source(path)")
    t0 = time.perf_counter()
    model = source.calibration_model
    if not model:
        raise RigCalibrationError("the source has no calibration_model description (dot grid and pins): is it "
                                  "a calibration pass?")
    pub = source.rig
    n_steps = len(pub["ccds"]) + 3 + bool(coplanarity)
    step = 0

    def done(message: str) -> None:
        nonlocal step
        step += 1
        logger.info(message)
        report(progress, step, n_steps)

    lines = source.xray_lines()
    dark, bright = source.xray_references()
    first = source.ticks.start
    faces = find_faces(lines, dark, bright, first_tick=first)
    sel = select_frames(faces, pub["ccds"])
    if frames:
        unknown = set(frames) - set(sel)
        if unknown:
            raise ValueError(f"frames: unknown camera(s) {sorted(unknown)}; cameras are {sorted(sel)}")
        sel.update({k: int(v) for k, v in frames.items()})
    done(f"faces at ticks {faces.back:.2f} (back) and {faces.front:.2f} (front); frames {sel}")
    ccd: dict[str, CcdResult] = {}
    for name in sorted(pub["ccds"]):
        tick = sel[name]
        frame = source.ccd_frame(name, tick)
        ccd[name] = calibrate_ccd_from_frame(frame, model, pub["ccds"][name], name=name, tick=tick,
                                             outlier_threshold=outlier_threshold)
        dropped = f", {len(ccd[name].dropped)} outlier(s) dropped" if ccd[name].dropped else ""
        done(f"{name}: {len(ccd[name].used)} dots, rms {ccd[name].calibration.errors['px']['rms']:.3f} px{dropped}")
    frame_offset = {}
    for name in ccd:
        face_tick = faces.front if pub["ccds"][name]["face"] == "front" else faces.back
        frame_offset[name] = (ccd[name].tick - face_tick) * float(pub["pitch_mm"])
    pins = np.asarray(model["pins"], dtype=np.float64).reshape(-1, 2)
    shadows = find_pin_shadows(lines, dark, bright, faces, len(pins))
    pixel_mm = float(pub["xray"]["pixel_mm"])
    xcal, shadow_pin, xdropped, xkeep = _calibrate_xray(pins, shadows, pixel_mm, outlier_threshold)
    done(f"xray: {len(xkeep)} pins, rms {xcal.errors['px']['rms']:.3f} px"
         + (f", {len(xdropped)} outlier(s) dropped" if xdropped else ""))
    # combined check on the pins (4.6.3)
    u_of_pin = {int(p): float(u) for p, u in zip(shadow_pin, shadows.u)}
    combined, all_d = {}, []
    for name, r in ccd.items():
        m = r.match
        if len(m.pin_ids) == 0:
            continue
        xy = r.calibration.camera.unproject_to_plane(m.pin_pixels)
        u_est = xcal.camera.project(xy)
        u_ext = np.array([u_of_pin[int(p)] for p in m.pin_ids])
        combined[name] = {"pin_ids": m.pin_ids, "pin_pixels": m.pin_pixels, "u_extracted": u_ext,
                          "u_estimated": u_est}
        all_d.append(np.abs(u_est - u_ext))
    if not all_d:
        raise RigCalibrationError("combined check: no CCD sees a pin end in its calibration frame")
    errors = {}
    for name, r in ccd.items():
        errors[name] = _as_floats(r.calibration.errors)
    errors["xray"] = _as_floats(xcal.errors)
    errors["combined"] = _as_floats(error_statistics(np.concatenate(all_d), pixel_mm))
    result = RigCalibration(ccd=ccd, xray=xcal, faces=faces, frames=sel, shadows=shadows, shadow_pin=shadow_pin,
                            xray_dropped=xdropped, combined=combined, errors=errors, rig_public=pub)
    result.frame_offset_mm = frame_offset
    result.combined_by_camera = {n: _as_floats(error_statistics(np.abs(c["u_estimated"] - c["u_extracted"]), pixel_mm))
                                 for n, c in combined.items()}
    result.beam_cameras = {n: shift_camera_z(r.calibration.camera, frame_offset[n] if compensate_frame_offset
                                             else 0.0) for n, r in ccd.items()}
    result.frame_offset_compensated = bool(compensate_frame_offset)
    for name, r in ccd.items():
        c = pub["ccds"][name]
        result.uncertainty[name] = mapping_uncertainty(
            r.calibration, xcal, x_range=tuple(pub.get("belt_x_range", (-145.0, 145.0))),
            height_range=float(pub.get("belt_height_range", 55.0)), image_shape=(c["height"], c["width"]))
    for name, off in frame_offset.items():
        if abs(off) > 0.05 and compensate_frame_offset:
            note = (f"camera {name}: its face was {off:+.3f} mm from the beam plane in the calibration frame (tick "
                    f"{ccd[name].tick}); the camera was moved by that much into the beam frame (the face crossing "
                    "is sub-tick from the X-ray image)")
            result.notes.append(note)
            logger.info(note)
    done(f"combined check: rms {errors['combined']['px']['rms']:.3f} px on the pins "
         f"({', '.join(sorted(combined))})")
    if coplanarity:
        try:
            result.coplanarity = estimate_coplanarity(source, result)
        except (RuntimeError, ValueError) as exc:  # an estimate we cannot make is reported, not fatal
            result.coplanarity = {"error": str(exc)}
            note = f"coplanarity not estimated: {exc}"
            result.notes.append(note)
            warnings.warn(f"{note}; the LUTs assume a laser sheet in the beam plane", RigCalibrationWarning,
                          stacklevel=2)
            done(note)
        else:
            cp = result.coplanarity
            done(f"laser sheet: offset {cp['offset_mm']:+.3f} mm, tilt_x {1e3 * cp['tilt_x']:+.2f} mrad, "
                 f"tilt_y {1e3 * cp['tilt_y']:+.2f} mrad from the beam plane")
    plane = result.laser_sheet()
    result.sheet_cameras = {n: sheet_camera(c, plane if plane["applied"] else None)
                            for n, c in result.beam_cameras.items()}
    result.seconds = time.perf_counter() - t0
    return result


def _as_floats(stats: dict) -> dict:
    return {u: {k: float(v) for k, v in s.items()} for u, s in stats.items()}
