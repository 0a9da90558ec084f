"""Benchmark of the rig twin and the calibration from images.

    python benchmarks/bench_rig.py [--quick]

1. One CCD frame of the calibration model: our numba ray caster (adaptive 3 x 3
   anti-aliasing) against the plain vectorised numpy ray caster a user would
   write (3 x 3 rays for every pixel), same scene, same true camera; prints the
   ratio and the largest grey-level difference (a cross-check of the kernel).
2. The default calibration pass: simulate into a temporary recording (target
   < 20 s) and calibrate from it (target < 20 s); prints both and the errors.
3. ``--mc N``: N seeds of the live twin; calibrated vs true mapping error
   against the predicted (first-order) standard deviation, and the spread of
   the combined RMS (a Monte-Carlo check of the uncertainty report).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def numpy_render(block, ccd, tick, pitch, laser, ss=3, chunk=40):
    """Plain numpy ray caster of the calibration model (every pixel ss x ss rays)."""
    s = block.spec
    cam = ccd.camera()
    C = cam.center_world.copy()
    C[2] -= tick * pitch
    H, W = ccd.height, ccd.width
    out = np.zeros((H, W))
    off = (np.arange(ss) + 0.5) / ss - 0.5
    for r0 in range(0, H, chunk):
        rows = np.arange(r0, min(H, r0 + chunk))
        v, u, sv, su = np.meshgrid(rows, np.arange(W), off, off, indexing="ij")
        pu, pv = (u + su).ravel(), (v + sv).ravel()
        sen = cam.sensor
        xd = (pu - cam.cx) * sen.dpx / sen.sx
        yd = (pv - cam.cy) * sen.dpy
        g = 1 + cam.kappa1 * (xd ** 2 + yd ** 2)
        d = np.column_stack([xd * g, yd * g, np.full_like(xd, cam.f)]) @ cam.R
        with np.errstate(divide="ignore", invalid="ignore"):
            t_belt = np.where(d[:, 1] > 0, -C[1] / d[:, 1], np.inf)
            lo = np.array([s.x_min, -s.height, block.z_front])
            hi = np.array([s.x_max, 0.0, block.z_back])
            t1 = (lo - C) / d
            t2 = (hi - C) / d
        tmin_ax = np.minimum(t1, t2)
        tmax = np.max(np.where(np.isnan(tmin_ax), -np.inf, tmin_ax), axis=1)
        axis = np.argmax(np.where(np.isnan(tmin_ax), -np.inf, tmin_ax), axis=1)
        tfar = np.min(np.where(np.isnan(np.maximum(t1, t2)), np.inf, np.maximum(t1, t2)), axis=1)
        box = (tmax <= tfar) & (tmax > 0) & (tmax < t_belt)
        t = np.where(box, tmax, t_belt)
        P = C + t[:, None] * d
        alb = np.full(len(t), s.albedo_belt)
        lit = ~box
        top = box & (axis == 1) & (d[:, 1] > 0)
        side = box & ((axis == 0) | ((axis == 1) & (d[:, 1] <= 0)))
        alb[top] = s.albedo_top
        lit |= top
        alb[side] = s.albedo_side
        for face, dots, sm in ((box & (axis == 2) & (d[:, 2] > 0), block.dots_front, block.smudges_front),
                               (box & (axis == 2) & (d[:, 2] <= 0), block.dots_back, block.smudges_back)):
            if not face.any():
                continue
            a = np.full(face.sum(), s.albedo_face)
            X, Y = P[face, 0], P[face, 1]
            dd = dots.reshape(-1, 3)
            inside = ((X[:, None] - dd[None, :, 0]) ** 2 + (Y[:, None] - dd[None, :, 1]) ** 2) < dd[None, :, 2] ** 2
            a[inside.any(axis=1)] = s.albedo_dot
            pin = ((X[:, None] - block.pins[None, :, 0]) ** 2 + (Y[:, None] - block.pins[None, :, 1]) ** 2
                   < block.pins[None, :, 2] ** 2).any(axis=1)
            a[pin] = s.albedo_pin
            smd = ((X[:, None] - sm[None, :, 0]) ** 2 + (Y[:, None] - sm[None, :, 1]) ** 2
                   < sm[None, :, 2] ** 2).any(axis=1)
            a[smd] = s.albedo_dot
            alb[face] = a
        val = alb * ccd.ambient
        Zw = P[:, 2] + tick * pitch
        dz = (Zw - laser.z_at(P[:, 0], P[:, 1])) / laser.sigma_mm
        val += np.where(lit & (dz ** 2 < 50), alb * ccd.laser_peak * np.exp(-0.5 * dz ** 2), 0.0)
        out[rows] = val.reshape(len(rows), W, ss * ss).mean(axis=2)
    return out.astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="only the renderer comparison")
    ap.add_argument("--mc", type=int, default=0, help="Monte-Carlo seeds of the uncertainty check")
    args = ap.parse_args()
    from foodvision.sim.twin import RigTwin

    twin = RigTwin(seed=0)
    block = twin.calibration_block()
    rig = twin.rig
    ccd = rig.ccds["A1"]
    tick = round(rig.face_ticks()["front"])
    block.render_ccd(ccd, tick, rig.pitch_mm, rig.laser)  # compile / load the cache
    n = 5
    t0 = time.perf_counter()
    for _ in range(n):
        ours = block.render_ccd(ccd, tick, rig.pitch_mm, rig.laser)
    t_ours = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    ref = numpy_render(block, ccd, tick, rig.pitch_mm, rig.laser)
    t_ref = time.perf_counter() - t0
    diff = np.abs(ours - ref)
    print(f"CCD frame 640x480 of the model: numba adaptive {1e3 * t_ours:.1f} ms, plain numpy 3x3 "
          f"{1e3 * t_ref:.1f} ms, speed-up x{t_ref / t_ours:.1f}; |difference| median {np.median(diff):.3f}, "
          f"99.9 % {np.percentile(diff, 99.9):.2f} grey levels (adaptive AA vs full 3x3)")
    if args.quick:
        return
    from foodvision.io.sources import open_source
    from foodvision.rig.calibrate import calibrate_rig
    from foodvision.sim.twin import simulate_recording

    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "REC"
        t0 = time.perf_counter()
        simulate_recording(rec, seed=0)
        t_sim = time.perf_counter() - t0
        t0 = time.perf_counter()
        cal = calibrate_rig(open_source(rec))
        t_cal = time.perf_counter() - t0
    print(f"default calibration pass: simulate {t_sim:.1f} s (target < 20 s), calibrate {t_cal:.1f} s "
          f"(target < 20 s); combined RMS {cal.errors['combined']['mm']['rms']:.3f} mm")
    if args.mc:
        import json

        from foodvision.rig.compare import compare_to_truth
        from foodvision.sim.twin import LiveSource

        act, pred, comb = [], [], []
        for seed in range(args.mc):
            src = LiveSource.calibration_pass(None, seed=100 + seed)
            c = calibrate_rig(src, coplanarity=False)
            d = json.loads(json.dumps(c.to_dict(), default=lambda o: np.asarray(o).tolist()))
            cmp = compare_to_truth(d, src.truth())
            for n in ("A1", "A2", "B1", "B2"):
                act.append(cmp["mapping_mm"][n])
                pred.append(c.uncertainty[n]["rms_mm"])
            comb.append(c.errors["combined"]["mm"]["rms"])
        act, pred = np.asarray(act), np.asarray(pred)
        print(f"Monte-Carlo over {args.mc} seeds: mapping vs truth RMS {np.sqrt(np.mean(act ** 2)):.4f} mm, "
              f"predicted sd RMS {np.sqrt(np.mean(pred ** 2)):.4f} mm, ratio "
              f"{np.sqrt(np.mean(act ** 2) / np.mean(pred ** 2)):.2f} (1 = uncertainty right); worst camera "
              f"{act.max():.4f} mm; combined RMS {np.mean(comb):.4f} +- {np.std(comb):.4f} mm")


if __name__ == "__main__":
    main()
