"""HTML report of a rig calibration: tables 4.1-4.3 and the figures of section 4.6.

Tables: error statistics of every CCD (4.1), the X-ray camera (4.2) and the
combined CCD-to-X-ray mapping (4.3), in pixels and mm; the parameters with
their standard deviations; both objectives of the CCD solve; the outliers
dropped; the laser/X-ray coplanarity estimate.  Figures: error against
radius (4.14), the original and undistorted model image (4.15), extracted
against estimated detector coordinates (4.16, 4.18), error against detector
coordinate (4.17, 4.19), residual vectors per camera, and the X-ray face
profile that selected the frames (4.11).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from foodvision.report.html import HtmlReport, error_stats_table  # noqa: E402

__all__ = ["write_report", "undistort_image"]


def undistort_image(image: np.ndarray, cam) -> np.ndarray:
    """The image an ideal (distortion-free) camera with the same f, centre and pose would take (fig. 4.15b)."""
    h, w = image.shape
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    src = cam.distort_pixels(np.column_stack([cols.ravel(), rows.ravel()]))
    mx = src[:, 0].reshape(h, w).astype(np.float32)
    my = src[:, 1].reshape(h, w).astype(np.float32)
    return cv2.remap(image, np.nan_to_num(mx, nan=-1), np.nan_to_num(my, nan=-1), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def write_report(cal, source, folder: str | os.PathLike, *, truth_comparison: dict | None = None,
                 overwrite: bool = True) -> Path:
    """Write ``index.html`` and its PNG figures into ``folder``; returns the page path.

    Parameters
    ----------
    cal : RigCalibration
    source : Source
        The calibration pass (for the frames shown).
    folder : path-like
    truth_comparison : dict, optional
        :func:`foodvision.rig.compare.compare_to_truth` output (twin only).
    """
    rep = HtmlReport(folder, "Rig calibration from one pass of the calibration model")
    rep.paragraph(f"Model faces in the beam plane at ticks {cal.faces.back:.3f} (back, leading) and "
                  f"{cal.faces.front:.3f} (front); calibration frames: "
                  + ", ".join(f"{k} -> tick {v}" for k, v in sorted(cal.frames.items()))
                  + f".  Calibrated in {cal.seconds:.2f} s.")
    for note in cal.notes:
        rep.paragraph(note, note=True)
    # fig 4.11 analogue: face profile
    fig, ax = plt.subplots(figsize=(6, 2.6))
    t = np.arange(len(cal.faces.profile)) + cal.faces.first_tick
    ax.plot(t, cal.faces.profile, ".-")
    for v, lab in ((cal.faces.back, "back"), (cal.faces.front, "front")):
        ax.axvline(v, color="r", lw=0.8)
        ax.text(v, 1.05, lab, color="r", ha="center")
    ax.axhline(0.5, color="gray", lw=0.5)
    ax.set_xlabel("encoder tick")
    ax.set_ylabel("attenuated fraction")
    rep.figure(fig, "faces", "Fig. 4.11: the model's faces found in the X-ray image (1/2 crossings) select the "
                             "CCD frames.")

    rep.heading("Tables 4.1-4.3: error statistics")
    h, rows = error_stats_table({k: cal.errors[k] for k in sorted(cal.ccd)})
    rep.table(h, rows, "Table 4.1: CCD cameras (extracted vs re-projected dots)")
    h, rows = error_stats_table({"xray": cal.errors["xray"]})
    rep.table(h, rows, "Table 4.2: X-ray line-scan camera (pin shadows)")
    h, rows = error_stats_table({**{k: v for k, v in sorted(getattr(cal, "combined_by_camera", {}).items())},
                                 "combined (all)": cal.errors["combined"]})
    rep.table(h, rows, "Table 4.3: combined CCD -> X-ray mapping on the pins each CCD sees (pin end pixel -> "
                       "laser plane -> detector u' against the extracted shadow)")

    rep.heading("Parameters and standard deviations")
    prow = []
    for n in sorted(cal.ccd):
        c = cal.ccd[n].calibration
        cam = c.camera
        prow.append([n, cam.f, c.std.get("f", np.nan), cam.kappa1, c.std.get("kappa1", np.nan), cam.cx,
                     c.std.get("cx", np.nan), cam.cy, c.std.get("cy", np.nan), *cam.T, c.n_points])
    rep.table(["camera", "f mm", "sd", "kappa1", "sd", "cx", "sd", "cy", "sd", "Tx", "Ty", "Tz", "dots"], prow,
              "Tsai parameters (pixel re-projection objective)")
    alt = []
    for n in sorted(cal.ccd):
        a = cal.ccd[n].calibration.alternatives
        for obj in ("tsai", "pixel"):
            if obj in a and "errors" in a[obj]:
                e = a[obj]["errors"]
                px = e.get("px", e)
                alt.append([n, obj, px.get("rms", px.get("rms_px", np.nan)), px.get("max", px.get("max_px", np.nan))])
    if alt:
        rep.table(["camera", "objective", "RMS px", "MAX px"], alt, "Both objectives of the CCD solve "
                                                                     "(eq. 4.20 vs pixel re-projection)")
    x = cal.xray
    rep.table(["f' px", "u0' px", "theta rad", "tx mm", "ty mm", "index direction"],
              [[x.camera.f, x.camera.u0, x.camera.theta, x.camera.tx, x.camera.ty, x.camera.to_dict().get(
                  "index_direction", "")],
               [x.std.get("f", np.nan), x.std.get("u0", np.nan), x.std.get("theta", np.nan), x.std.get("tx", np.nan),
                x.std.get("ty", np.nan), "sd"]], "X-ray camera")

    if cal.uncertainty:
        rep.table(["camera", "predicted sd RMS mm", "MAX mm", "CCD part mm", "X-ray part mm", "pixels"],
                  [[n, u["rms_mm"], u["max_mm"], u["ccd_part_mm"], u["xray_part_mm"], u["n_pixels"]]
                   for n, u in sorted(cal.uncertainty.items())],
                  "Predicted (first-order) standard deviation of the CCD -> X-ray mapping over the belt region")

    rep.heading("Outliers dropped")
    drops = [d for r in cal.ccd.values() for d in r.dropped] + list(cal.xray_dropped)
    if drops:
        rep.table(["camera", "feature", "residual px", "robust sigma px"],
                  [[d["camera"], str(d.get("dot", d.get("pin"))), d["residual_px"], d["robust_sigma_px"]]
                   for d in drops])
    else:
        rep.paragraph("None.")

    # fig 4.14: error vs radius; residual vectors
    names = sorted(cal.ccd)
    fig, axs = plt.subplots(1, len(names), figsize=(3.2 * len(names), 2.8), sharey=True)
    fig2, axs2 = plt.subplots(1, len(names), figsize=(3.2 * len(names), 2.8))
    for ax, ax2, n in zip(np.atleast_1d(axs), np.atleast_1d(axs2), names):
        c = cal.ccd[n].calibration
        px = cal.ccd[n].match.pixels[cal.ccd[n].used]
        rad = np.hypot(px[:, 0] - c.camera.cx, px[:, 1] - c.camera.cy)
        ax.plot(rad, c.distances_px, "*", ms=4)
        ax.set_title(n)
        ax.set_xlabel("radius (px)")
        res = c.residuals_px
        ax2.quiver(px[:, 0], px[:, 1], res[:, 0], res[:, 1], angles="xy", scale_units="xy", scale=0.02, width=0.004)
        for d in cal.ccd[n].dropped:
            ax2.plot(*d["pixel"], "rx")
        ax2.set_xlim(0, 640)
        ax2.set_ylim(480, 0)
        ax2.set_title(f"{n} residuals x50")
    np.atleast_1d(axs)[0].set_ylabel("error (px)")
    fig.tight_layout()
    fig2.tight_layout()
    rep.figure(fig, "fig4_14_error_vs_radius", "Fig. 4.14: CCD error against distance to the principal point.")
    rep.figure(fig2, "residual_vectors", "Re-projected minus extracted dots (x50); red crosses: outliers dropped.")

    # fig 4.15: original and undistorted model image
    n0 = names[0]
    try:
        img = source.ccd_frame(n0, cal.frames[n0])
        und = undistort_image(img, cal.ccd[n0].calibration.camera)
        fig, axs = plt.subplots(1, 2, figsize=(9, 3.6))
        axs[0].imshow(img, cmap="gray", vmin=0, vmax=255)
        m = cal.ccd[n0].match
        axs[0].plot(m.pixels[:, 0], m.pixels[:, 1], "r+", ms=4)
        axs[0].set_title(f"{n0} tick {cal.frames[n0]}: dots matched")
        axs[1].imshow(und, cmap="gray", vmin=0, vmax=255)
        axs[1].set_title("undistorted")
        fig.tight_layout()
        rep.figure(fig, "fig4_15_model_image", "Fig. 4.15: the model image and its undistorted version.")
    except LookupError:
        pass

    # figs 4.16-4.19
    def pair(series, stem, title, figs):
        fig, axs = plt.subplots(1, 2, figsize=(9.5, 3.6))
        lo, hi = np.inf, -np.inf
        for lab, u_ext, u_est in series:
            axs[0].plot(u_ext, u_est, "*", label=lab)
            axs[1].plot(u_ext, np.abs(u_est - u_ext), "*", label=lab)
            lo, hi = min(lo, u_ext.min(), u_est.min()), max(hi, u_ext.max(), u_est.max())
        axs[0].plot([lo, hi], [lo, hi], "k-", lw=0.5)
        axs[0].set_xlabel("extracted u' (px)")
        axs[0].set_ylabel("estimated u' (px)")
        axs[0].set_title(f"Fig. {figs.split('-')[0]}: extracted vs estimated")
        axs[1].set_xlabel("extracted u' (px)")
        axs[1].set_ylabel("|error| (px)")
        axs[1].set_title(f"Fig. {figs.split('-')[1]}: error vs detector coordinate")
        if len(series) > 1:
            axs[1].legend(fontsize=7, ncol=2)
        fig.tight_layout()
        rep.figure(fig, stem, f"Figs. {figs}: {title}")

    u_sh = cal.shadows.u
    keep = np.ones(len(u_sh), bool)
    dropped_pins = {d["pin"] for d in cal.xray_dropped}
    keep &= np.array([int(p) not in dropped_pins for p in cal.shadow_pin])
    u_est = cal.xray.camera.project(np.asarray(source.calibration_model["pins"], float)[cal.shadow_pin[keep]])
    pair([("xray", u_sh[keep], u_est)], "fig4_16_17_xray",
         "X-ray camera: extracted vs estimated shadows; error against detector coordinate.", "4.16-4.17")
    pair([(n, np.asarray(c["u_extracted"]), np.asarray(c["u_estimated"])) for n, c in sorted(cal.combined.items())],
         "fig4_18_19_combined", "combined CCD -> X-ray on the pins; error against detector coordinate.",
         "4.18-4.19")

    if cal.coplanarity:
        rep.heading("Laser sheet vs X-ray fan beam (chapter 7)")
        c = cal.coplanarity
        if "error" in c:
            rep.paragraph(f"Not estimated: {c['error']}", note=True)
        else:
            rep.table(["offset mm", "sd", "tilt_x mrad", "sd", "tilt_y mrad", "sd", "fit RMS mm", "points"],
                      [[c["offset_mm"], c["offset_mm_std"], 1e3 * c["tilt_x"], 1e3 * c["tilt_x_std"],
                        1e3 * c["tilt_y"], 1e3 * c["tilt_y_std"], c["rms_mm"], c["n_points"]]],
                      c["model"])
            ls = cal.laser_sheet() if hasattr(cal, "laser_sheet") else None
            if ls and ls["applied"]:
                rep.paragraph("The LUTs (RIG.luts.npz) are built from the laser-sheet cameras (RIG.json "
                              "ccd_laser_sheet): each stripe pixel maps to the (X_w, Y_w) of the estimated sheet "
                              "point, and the table <cam>_tick_offset gives the X-ray line delay "
                              + ls["tick_offset"].split(":")[0] + ".")
    if truth_comparison:
        rep.heading("Against the twin's truth")
        tc = truth_comparison
        rep.table(["camera", "mapping RMS mm", "mapping MAX mm", "laser-plane position RMS mm", "pixels"],
                  [[k, tc["mapping_mm"][k], tc["mapping_max_mm"][k], tc["world_mm"][k],
                    tc["n_pixels"].get(k, "")] for k in tc["mapping_mm"]])
    return rep.write(overwrite=overwrite)
