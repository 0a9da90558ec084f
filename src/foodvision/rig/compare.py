"""Compare a rig calibration with the twin's truth (a test and demo tool; pipelines never call it).

Both inputs have the ``RIG.json`` / ``truth.json`` schema.  The CCD-to-X-ray
mapping of each camera (CCD pixel -> laser plane -> detector coordinate u',
the content of LUT_POSITION) is evaluated on a grid of CCD pixels whose TRUE
ray meets the laser plane inside the belt region, for the calibrated and the
true rig; the differences are reported in detector pixels and in mm
(``* pixel_mm``), with the world-position difference on the laser plane.

When the truth has a ``laser`` sheet (possibly misaligned with the beam) the
mapping a range pixel really needs -- pixel -> the TRUE sheet point -> u' --
is compared too: with the rig's ``ccd_laser_sheet`` cameras (the corrected
LUTs) as ``sheet_mapping_mm`` and with the uncorrected ``ccd`` cameras (the
text's coplanar assumption) as ``sheet_mapping_uncorrected_mm``; the (X_w,
Y_w) position of the sheet point (which sets the height and LUT_PATH) as
``sheet_world_mm`` / ``sheet_world_uncorrected_mm``.
"""

from __future__ import annotations

import numpy as np

from foodvision.camera import LineScanCamera, TsaiCamera
from foodvision.rig.coplanarity import laser_points

__all__ = ["compare_to_truth"]


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


def compare_to_truth(rig: dict, truth: dict, *, x_range=None, height_range=None, step: int = 8) -> dict:
    """Differences between a calibrated rig and the truth over the belt region.

    Parameters
    ----------
    rig, truth : dict
        ``RIG.json`` and ``truth.json`` contents (keys ``ccd`` and ``xray``).
    x_range : (float, float), optional
        Belt region across, mm (default ``rig["belt_x_range"]``).
    height_range : float, optional
        Height of the region above the belt, mm (default ``rig["belt_height_range"]``).
    step : int
        CCD pixel grid spacing.

    Returns
    -------
    dict
        ``mapping_mm`` {camera: RMS of |u'_cal - u'_true| * pixel_mm, "all": ...},
        ``mapping_max_mm``, ``world_mm`` {camera: RMS of the (X_w, Y_w) difference},
        ``params`` {camera: {name: [estimate, truth]}}, ``n_pixels``; with a
        ``laser`` in the truth also ``sheet_mapping_mm`` and
        ``sheet_mapping_uncorrected_mm``, ``sheet_world_mm``, ``sheet_world_uncorrected_mm``
        {camera: RMS mm, "all": ...} (module docstring).
    """
    xr = x_range if x_range is not None else rig.get("belt_x_range", [-145.0, 145.0])
    hr = height_range if height_range is not None else rig.get("belt_height_range", 55.0)
    xray_c = LineScanCamera.from_dict(rig["xray"])
    xray_t = LineScanCamera.from_dict(truth["xray"])
    pmm = float(truth["xray"].get("pixel_mm", 0.4))
    out = {"mapping_mm": {}, "mapping_max_mm": {}, "world_mm": {}, "params": {}, "n_pixels": {}}
    all_du, all_dw = [], []
    laser = truth.get("laser")
    sheet = {"": ([], [], rig.get("ccd_laser_sheet", rig["ccd"])),
             "_uncorrected": ([], [], rig["ccd"])} if laser else {}
    for key in sheet:
        out[f"sheet_mapping{key}_mm"], out[f"sheet_world{key}_mm"] = {}, {}
    for name, tc in truth["ccd"].items():
        if name not in rig["ccd"]:
            continue
        ct = TsaiCamera.from_dict(tc)
        cc = TsaiCamera.from_dict(rig["ccd"][name])
        w, h = int(tc.get("width", 640)), int(tc.get("height", 480))
        cols, rows = np.meshgrid(np.arange(0, w, step, dtype=float), np.arange(0, h, step, dtype=float))
        px = np.column_stack([cols.ravel(), rows.ravel()])
        xy_t = ct.unproject_to_plane(px)
        ok = np.isfinite(xy_t).all(axis=1) & (xy_t[:, 0] >= xr[0]) & (xy_t[:, 0] <= xr[1]) & \
            (xy_t[:, 1] <= 0.0) & (xy_t[:, 1] >= -hr)
        px, xy_t = px[ok], xy_t[ok]
        xy_c = cc.unproject_to_plane(px)
        du = np.abs(xray_c.project(xy_c) - xray_t.project(xy_t)) * pmm
        dw = np.hypot(*(xy_c - xy_t).T)
        good = np.isfinite(du) & np.isfinite(dw)
        du, dw = du[good], dw[good]
        out["mapping_mm"][name] = _rms(du)
        out["mapping_max_mm"][name] = float(du.max()) if du.size else float("nan")
        out["world_mm"][name] = _rms(dw)
        out["n_pixels"][name] = int(du.size)
        out["params"][name] = {k: [float(rig["ccd"][name][k]), float(tc[k])] for k in ("f", "kappa1", "cx", "cy")}
        out["params"][name]["T"] = [list(map(float, rig["ccd"][name]["T"])), list(map(float, tc["T"]))]
        all_du.append(du)
        all_dw.append(dw)
        if sheet:
            P_t, _ = laser_points(ct, px, laser)
            u_t = xray_t.project(P_t[:, :2])
            for key, (acc, acc_w, cams) in sheet.items():
                xy_c = TsaiCamera.from_dict(cams[name]).unproject_to_plane(px)
                d = np.abs(xray_c.project(xy_c) - u_t) * pmm
                d_w = np.hypot(*(xy_c - P_t[:, :2]).T)
                good = np.isfinite(d) & np.isfinite(d_w)
                out[f"sheet_mapping{key}_mm"][name] = _rms(d[good])
                out[f"sheet_world{key}_mm"][name] = _rms(d_w[good])
                acc.append(d[good])
                acc_w.append(d_w[good])
    du, dw = np.concatenate(all_du), np.concatenate(all_dw)
    out["mapping_mm"]["all"] = _rms(du)
    out["mapping_max_mm"]["all"] = float(du.max())
    out["world_mm"]["all"] = _rms(dw)
    for key, (acc, acc_w, _) in sheet.items():
        out[f"sheet_mapping{key}_mm"]["all"] = _rms(np.concatenate(acc))
        out[f"sheet_world{key}_mm"]["all"] = _rms(np.concatenate(acc_w))
    out["params"]["xray"] = {k: [float(rig["xray"][k]), float(truth["xray"][k])] for k in ("f", "u0", "theta", "tx",
                                                                                            "ty")}
    return out
