"""Demo section: calibration from simulated point correspondences.

A CCD camera (Pulnix TM-6740CL-like: 640 x 480, 7.4 um pixels, 0.25 mm/px on
the laser plane) viewing the calibration model's dot grid in the laser plane
from upstream, and the X-ray line-scan camera (1280 pixels at 0.4 mm) seeing
the model's steel pins.  Known truth, Gaussian noise on the extracted points;
both cameras are calibrated, tables 4.1-4.3 are printed with the truth
comparison, the LUTs are built from the estimates and checked against the
LUTs of the true cameras.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from foodvision.camera import (
    LineScanCamera,
    SensorConstants,
    TsaiCamera,
    build_ccd_xray_luts,
    calibrate_linescan,
    calibrate_tsai,
    error_statistics,
)
from foodvision.camera.cli import errors_table
from foodvision.camera.errors import CalibrationWarning
from foodvision.io.atomic import atomic_write_npz

__all__ = ["run", "demo_ccd", "demo_xray", "dot_grid", "pin_grid"]


def demo_ccd() -> TsaiCamera:
    """The true CCD of the demo: 45 deg view of the laser plane from upstream, 405 mm away."""
    sensor = SensorConstants(dx=0.0074, dy=0.0074, ncx=640, nfx=640, sx=1.0)
    target = np.array([0.0, -30.0, 0.0])
    view = np.array([0.0, np.sin(np.radians(45)), np.cos(np.radians(45))])  # toward +Z (downstream), down
    eye = target - 405.0 * view
    return TsaiCamera.look_at(sensor, 12.0, -1.5e-3, eye=eye, target=target, up=[0.0, -1.0, 0.0],
                              cx=322.5, cy=238.0)


def demo_xray() -> LineScanCamera:
    """The true X-ray camera: focal spot 650 mm above the belt, detector 60 mm below, 1280 x 0.4 mm."""
    return LineScanCamera.from_geometry(source_xy=(4.0, -650.0), detector_origin_xy=(256.0, 60.0),
                                        detector_direction=(-1.0, 0.012), pixel_mm=0.4)


def dot_grid() -> np.ndarray:
    """Dot centres of the model's face: 13 x 6 at 10 mm, heights 5..55 mm, Zw = 0, (N, 3) mm."""
    X, Y = np.meshgrid(np.arange(-60.0, 61.0, 10.0), np.arange(-55.0, -4.0, 10.0))
    return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])


def pin_grid() -> np.ndarray:
    """Steel pins: 13 across at 20 mm, at heights 10, 30, 50 mm, (N, 2) mm."""
    X, Y = np.meshgrid(np.arange(-120.0, 121.0, 20.0), np.array([-50.0, -30.0, -10.0]))
    return np.column_stack([X.ravel(), Y.ravel()])


def _truth_table(title, names, truth, est, std, scale=None):
    from rich.table import Table
    t = Table(title=title)
    for c in ("parameter", "truth", "estimate", "std", "(est - truth) / std"):
        t.add_column(c, justify="left" if c == "parameter" else "right")
    devs = {}
    for i, n in enumerate(names):
        s = 1.0 if scale is None else scale[i]
        dev = (est[i] - truth[i]) / std[n] if std[n] > 0 else float("nan")
        devs[n] = float(dev)
        t.add_row(n, f"{truth[i] * s:.6g}", f"{est[i] * s:.6g}", f"{std[n] * s:.3g}", f"{dev:+.2f}")
    return t, devs


def _report(out: Path, cal, xcal, comb, px, pins, u) -> None:
    """HTML page with tables 4.1-4.3 and figures 4.14 / 4.17 (error vs radius / detector position)."""
    import matplotlib.pyplot as plt

    from foodvision.report.html import HtmlReport, error_stats_table

    rep = HtmlReport(out / "report", "Calibration from simulated point correspondences")
    header, rows = error_stats_table({"CCD (table 4.1)": cal.errors, "X-ray (table 4.2)": xcal.errors,
                                      "combined (table 4.3)": comb})
    rep.table(header, rows, caption="Distance between extracted and re-projected points")
    fig, ax = plt.subplots(figsize=(5, 3.2))
    radius = np.hypot(px[:, 0] - cal.camera.cx, px[:, 1] - cal.camera.cy)
    ax.plot(radius, cal.distances_px, "o", ms=3)
    ax.set_xlabel("distance to the principal point (px)")
    ax.set_ylabel("re-projection error (px)")
    rep.figure(fig, "fig4_14_ccd_error_vs_radius", "CCD error vs radius (figure 4.14): flat = distortion modelled")
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(u, np.abs(xcal.residuals_px), "o", ms=3)
    ax.set_xlabel("extracted u' (detector px)")
    ax.set_ylabel("|error| (px)")
    rep.figure(fig, "fig4_17_xray_error", "X-ray error over the detector (figure 4.17)")
    if cal.warnings or xcal.warnings:
        rep.paragraph("Warnings: " + " | ".join(cal.warnings + xcal.warnings), note=True)
    rep.write()


def run(console, out: Path, seed: int, quick: bool) -> dict:
    """Simulate, calibrate and report; see the module docstring."""
    from foodvision.io.calibration import save_calibration

    rng = np.random.default_rng(seed)
    noise_ccd, noise_xray = 0.3, 0.4  # px, about what the text's tables show
    ccd_true, xr_true = demo_ccd(), demo_xray()

    # --- CCD (table 4.1)
    P = dot_grid()
    px = ccd_true.project(P) + rng.normal(0.0, noise_ccd, (len(P), 2))
    t0 = time.perf_counter()
    with warnings.catch_warnings():       # printed below with the tables, not twice
        warnings.simplefilter("ignore", CalibrationWarning)
        cal = calibrate_tsai(P, px, ccd_true.sensor, 320.0, 240.0)
    t_ccd = time.perf_counter() - t0
    console.print(f"CCD: {len(P)} dots, noise {noise_ccd} px, calibrated in {t_ccd * 1e3:.1f} ms")
    console.print(errors_table("Table 4.1 style: CCD camera calibration error", cal.errors, digits=3))
    scale = [1, 1, 180 / np.pi, 180 / np.pi, 180 / np.pi, 1, 1, 1, 1, 1]
    tt, dev_ccd = _truth_table("CCD truth comparison (angles in deg)", cal.param_names, ccd_true.params,
                               cal.camera.params, cal.std, scale)
    console.print(tt)
    console.print(f"pixel RMS, eq. 4.20 objective: {cal.alternatives['tsai']['errors']['px']['rms']:.4f} px; "
                  f"pixel objective: {cal.alternatives['pixel']['errors']['px']['rms']:.4f} px")
    for w in cal.warnings:
        console.print(f"[yellow]warning:[/] {w}")

    # --- X-ray (table 4.2)
    pins = pin_grid()
    u = xr_true.project(pins) + rng.normal(0.0, noise_xray, len(pins))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        xcal = calibrate_linescan(pins, u, pixel_mm=0.4)
    t_xr = time.perf_counter() - t0
    console.print(f"X-ray: {len(pins)} pins, noise {noise_xray} px, calibrated in {t_xr * 1e3:.1f} ms")
    console.print(errors_table("Table 4.2 style: X-ray line-scan camera calibration error", xcal.errors, digits=3))
    names = ("f", "u0", "theta", "tx", "ty")
    tx_, dev_xr = _truth_table("X-ray truth comparison (theta in deg)", names, xr_true.params, xcal.camera.params,
                               xcal.std, [1, 1, 180 / np.pi, 1, 1])
    console.print(tx_)
    console.print(f"focal spot: truth {np.round(xr_true.source_xy, 2).tolist()} mm, estimate "
                  f"{np.round(xcal.camera.source_xy, 2).tolist()} +- "
                  f"({xcal.std['source_x']:.2f}, {xcal.std['source_y']:.2f}) mm")
    for w in xcal.warnings:
        console.print(f"[yellow]warning:[/] {w}")

    # --- combined (table 4.3): pins seen by the CCD, mapped to the detector through both calibrations
    Ppins = np.column_stack([pins, np.zeros(len(pins))])
    pins_ccd = ccd_true.project(Ppins) + rng.normal(0.0, noise_ccd, (len(pins), 2))
    u_hat = xcal.camera.project(cal.camera.unproject_to_plane(pins_ccd))
    inside = (pins_ccd[:, 0] >= 0) & (pins_ccd[:, 0] <= 639) & (pins_ccd[:, 1] >= 0) & (pins_ccd[:, 1] <= 479)
    ok = np.isfinite(u_hat) & inside  # only pins the CCD actually sees
    comb = error_statistics(np.abs(u_hat[ok] - u[ok]), 0.4)
    console.print(errors_table(f"Table 4.3 style: combined CCD -> X-ray mapping error ({int(ok.sum())} pins)",
                               comb, digits=3))

    # --- LUTs from the estimates vs from the truth
    build_ccd_xray_luts(cal.camera, xcal.camera, image_shape=(2, 2))  # load the compiled kernel first
    t0 = time.perf_counter()
    luts = build_ccd_xray_luts(cal.camera, xcal.camera, image_shape=(480, 640), height_range_mm=(0.0, 60.0))
    t_lut = time.perf_counter() - t0
    luts_true = build_ccd_xray_luts(ccd_true, xr_true, image_shape=(480, 640), height_range_mm=(0.0, 60.0))
    both = luts.valid & luts_true.valid
    du = np.abs(luts.position[both] - luts_true.position[both])
    dD = np.abs(luts.path[both] - luts_true.path[both])
    console.print(f"LUTs 640 x 480 built in {t_lut * 1e3:.0f} ms; {luts.valid.mean() * 100:.1f} % of pixels see the "
                  f"belt region; vs truth: |du'| median {np.median(du):.3f} px, max {du.max():.3f} px; "
                  f"|dD| median {np.median(dD):.3f} mm, max {dD.max():.3f} mm")
    _report(Path(out), cal, xcal, comb, px, pins, u)
    f1 = save_calibration(Path(out) / "ccd_A1.json", cal, name="A1")
    f2 = save_calibration(Path(out) / "xray.json", xcal, name="xray")
    atomic_write_npz(Path(out) / "luts.npz", luts.to_arrays())
    console.print(f"wrote {f1.name}, {f2.name}, luts.npz, report/index.html")
    return {
        "ccd": {"errors": cal.errors, "deviation_sigmas": dev_ccd, "Tz_over_f": float(cal.camera.T[2] / cal.camera.f),
                "warnings": cal.warnings},
        "xray": {"errors": xcal.errors, "deviation_sigmas": dev_xr, "warnings": xcal.warnings},
        "combined": comb,
        "luts": {"seconds": t_lut, "valid_fraction": float(luts.valid.mean()),
                 "max_abs_du_px": float(du.max()), "max_abs_dD_mm": float(dD.max())},
    }
