"""``foodvision demo`` section: simulate the calibration pass, calibrate from its images, compare with truth."""

from __future__ import annotations

import json
from pathlib import Path

from rich.table import Table

__all__ = ["run", "print_tables"]


def _jsonable(o):
    from foodvision.io.jsonfile import to_jsonable
    return to_jsonable(o, nonfinite="keep")


def print_tables(console, errors: dict, combined_by_camera: dict | None = None) -> None:
    """Print tables 4.1-4.3 (rich) from the ``errors`` dict of ``rig calibrate``.

    ``combined_by_camera`` (optional, same layout per CCD) adds table 4.3's per-camera rows.
    """
    titles = {"ccd": "Table 4.1: CCD cameras", "xray": "Table 4.2: X-ray line-scan camera",
              "combined": "Table 4.3: combined CCD -> X-ray"}
    groups = {"ccd": [k for k in ("A1", "A2", "B1", "B2") if k in errors], "xray": ["xray"],
              "combined": ["combined"]}
    for g, names in groups.items():
        t = Table(title=titles[g])
        t.add_column("camera")
        t.add_column("unit")
        for k in ("MEAN", "RMS", "STD", "MAX"):
            t.add_column(k, justify="right")
        rows = [(n, errors[n]) for n in names]
        if g == "combined" and combined_by_camera:
            rows = [(n, combined_by_camera[n]) for n in sorted(combined_by_camera)] + [("all", errors["combined"])]
        for n, err in rows:
            for unit, label in (("px", "Pixel"), ("mm", "mm")):
                e = err[unit]
                t.add_row(n, label, *(f"{e[k]:.3f}" for k in ("mean", "rms", "std", "max")))
        console.print(t)


def run(console, out: Path, seed: int, quick: bool) -> dict:
    """Simulate + calibrate into ``out``; print the tables and the comparison with the twin's truth."""
    from foodvision.io.sources import open_source
    from foodvision.rig.calibrate import calibrate_rig
    from foodvision.rig.compare import compare_to_truth
    from foodvision.rig.report import write_report
    from foodvision.sim.twin import simulate_recording

    out = Path(out)
    rec = out / "calibration_pass"
    with console.status("simulating the calibration pass"):
        sim = simulate_recording(rec, seed=seed)
    console.print(f"recording {rec}: {sim['n_ticks']} ticks; faces at ticks {sim['face_ticks']}")
    src = open_source(rec)
    cal = calibrate_rig(src)
    rig_path = cal.save(out / "RIG.json")
    rig = json.loads(Path(rig_path).read_text())
    truth = json.loads((rec / "truth.json").read_text())  # the demo may look at the truth; pipelines never do
    cmp = compare_to_truth(rig, truth)
    page = write_report(cal, src, out / "RIG_report", truth_comparison=cmp)
    console.print(f"frames selected from the X-ray image: {cal.frames}")
    print_tables(console, cal.errors, cal.combined_by_camera)
    t = Table(title="Calibrated vs true CCD -> X-ray mapping over the belt region")
    t.add_column("camera")
    t.add_column("mapping RMS mm", justify="right")
    t.add_column("mapping MAX mm", justify="right")
    t.add_column("plane position RMS mm", justify="right")
    for k in cmp["mapping_mm"]:
        t.add_row(k, f"{cmp['mapping_mm'][k]:.4f}", f"{cmp['mapping_max_mm'][k]:.4f}", f"{cmp['world_mm'][k]:.4f}")
    console.print(t)
    cp = cal.coplanarity or {}
    if "offset_mm" in cp:
        console.print(f"laser sheet vs beam plane: offset {cp['offset_mm']:+.3f} mm, tilt_x "
                      f"{1e3 * cp['tilt_x']:+.2f} mrad, tilt_y {1e3 * cp['tilt_y']:+.2f} mrad "
                      f"(truth: {truth['laser']['offset_mm']:+.3f} mm, {1e3 * truth['laser']['tilt_x']:+.2f}, "
                      f"{1e3 * truth['laser']['tilt_y']:+.2f} mrad)")
    console.print(f"report: {page}")
    misaligned = None
    if not quick:  # chapter 7: a laser sheet 0.6 mm off and tilted, estimated from the same kind of pass
        from foodvision.sim.rig import default_rig
        from foodvision.sim.twin import LiveSource

        r = default_rig()
        r.laser.offset_mm, r.laser.tilt_x, r.laser.tilt_y = 0.6, 0.003, -0.001
        live = LiveSource.calibration_pass(r, seed=seed + 1)
        mcal = calibrate_rig(live)
        mc = mcal.coplanarity or {}
        if "offset_mm" in mc:
            console.print(f"misaligned sheet (truth +0.600 mm, +3.00 mrad, -1.00 mrad): estimated "
                          f"{mc['offset_mm']:+.3f} +- {mc['offset_mm_std']:.3f} mm, tilt_x {1e3 * mc['tilt_x']:+.2f} "
                          f"+- {1e3 * mc['tilt_x_std']:.2f} mrad, tilt_y {1e3 * mc['tilt_y']:+.2f} +- "
                          f"{1e3 * mc['tilt_y_std']:.2f} mrad")
            mcmp = compare_to_truth(json.loads(json.dumps(mcal.to_dict(), default=_jsonable)), live.truth())
            console.print(f"  LUT mapping on the true sheet, RMS: corrected {mcmp['sheet_mapping_mm']['all']:.3f} mm "
                          f"(sheet point {mcmp['sheet_world_mm']['all']:.3f} mm), coplanar assumption "
                          f"{mcmp['sheet_mapping_uncorrected_mm']['all']:.3f} mm (sheet point "
                          f"{mcmp['sheet_world_uncorrected_mm']['all']:.3f} mm)")
            mc = {**mc, "sheet_mapping_mm": mcmp["sheet_mapping_mm"]["all"],
                  "sheet_mapping_uncorrected_mm": mcmp["sheet_mapping_uncorrected_mm"]["all"]}
        misaligned = mc
    return {"misaligned_laser_estimate": misaligned, "errors": cal.errors, "combined_by_camera": cal.combined_by_camera,
            "mapping_vs_truth_mm": cmp["mapping_mm"], "frames": cal.frames,
            "coplanarity": cal.coplanarity, "rig": str(rig_path), "report": str(page),
            "outliers": [x for r in cal.ccd.values() for x in r.dropped] + cal.xray_dropped}
