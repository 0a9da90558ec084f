"""Benchmark: Tsai model selection on targets from dense to sparse -- held-out error of the full vs the chosen model.

    python benchmarks/bench_calib_select.py [--reps N] [--willson DIR]

For each synthetic scene family (number of target points, tilt of the target, the fraction of the
frame the target covers) it draws ``--reps`` random cameras (Pulnix-like 640 x 480 sensor, 8 mm lens,
|kappa1| <= 3e-4 1/mm^2, principal point within 4 px of the sensor centre, 0.3 px image noise),
calibrates the full Tsai model (``calibrate_tsai``) and the model ``select_tsai_model`` chooses, and
prints the held-out reprojection error of both: RMS distance to *new* noisy image points spread over the
whole frame (on the target plane), which is where the camera is used (a point a camera cannot image counts
as 10 px off).  Target points outside the frame are dropped; ``cover`` is the share of the frame their
bounding box spans.  A final row does the same on
Willson's ``cc_cd.dat`` (100 points) against his published model (``cc_cpcc.dat``); there no independent
points exist, so its held-out figure is the 10-fold cross-validated RMS on the points.

Willson's files are looked for in ``--willson DIR``, then ``tests/data/tsai-willson``; the row is
skipped (and said so) when absent.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

from foodvision.camera import CalibrationWarning, SensorConstants, TsaiCamera, calibrate_tsai, select_tsai_model

SENSOR = SensorConstants(dx=0.0074, dy=0.0074, ncx=640, nfx=640)
SIZE = (640, 480)
NOISE = 0.3

#: (label, points per side, tilt deg, half extent of the target mm) -- dense/wide/tilted to sparse/central/flat
SCENES = [
    ("dense, wide, 35 deg", 12, 35.0, 160.0),
    ("dense, wide, 15 deg", 12, 15.0, 160.0),
    ("medium, half frame", 7, 25.0, 90.0),
    ("sparse, half frame", 4, 25.0, 90.0),
    ("dense, central", 10, 20.0, 40.0),
    ("sparse, central", 4, 20.0, 40.0),
    ("sparse, central, 10 deg", 4, 10.0, 30.0),
    ("minimal (3 x 3), central", 3, 20.0, 40.0),
]


def scene(rng, n_side, tilt_deg, extent):
    t = np.radians(tilt_deg)
    cam = TsaiCamera.look_at(SENSOR, 8.0, rng.uniform(-3e-4, 3e-4), eye=[0.0, -500 * np.sin(t), -500 * np.cos(t)],
                             target=[0, 0, 0], up=[0, -1, 0], cx=320 + rng.uniform(-4, 4), cy=240 + rng.uniform(-4, 4))
    g = np.linspace(-extent, extent, n_side)
    X, Y = np.meshgrid(g, g)
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    px = cam.project(P)
    inside = np.isfinite(px).all(axis=1) & (px[:, 0] >= 0) & (px[:, 0] <= SIZE[0] - 1) & (px[:, 1] >= 0) \
        & (px[:, 1] <= SIZE[1] - 1)
    P, px = P[inside], px[inside]
    # held out: a grid over the whole frame, back-projected onto the target plane
    c, r = np.meshgrid(np.linspace(10, SIZE[0] - 11, 24), np.linspace(10, SIZE[1] - 11, 18))
    xy = cam.unproject_to_plane(np.column_stack([c.ravel(), r.ravel()]))
    Ph = np.column_stack([xy, np.zeros(len(xy))])[np.isfinite(xy).all(axis=1)]
    cover = (np.ptp(px[:, 0]) * np.ptp(px[:, 1])) / (SIZE[0] * SIZE[1])
    return (P, px + rng.normal(0, NOISE, px.shape), Ph, cam.project(Ph) + rng.normal(0, NOISE, (len(Ph), 2)),
            cover)


def rms(cam, P, px):
    """RMS distance; a point the camera cannot image (NaN) counts as 10 px off."""
    d2 = np.sum((cam.project(P) - px) ** 2, axis=1)
    return float(np.sqrt(np.mean(np.where(np.isfinite(d2), d2, 100.0))))


def willson_dir(arg: str | None) -> Path | None:
    cands = [Path(arg)] if arg else []
    cands.append(Path(__file__).resolve().parents[1] / "tests" / "data" / "tsai-willson")
    for d in cands:
        if (d / "cc_cd.dat").is_file():
            return d
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=5, help="random cameras per scene family")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--willson", default=None, help="folder with Willson's cc_cd.dat and cc_cpcc.dat")
    args = ap.parse_args()
    warnings.simplefilter("ignore", CalibrationWarning)
    rng = np.random.default_rng(args.seed)
    print(f"held-out RMS reprojection error, px (new points over the whole {SIZE[0]} x {SIZE[1]} frame, "
          f"{NOISE} px noise; noise floor {NOISE * np.sqrt(2):.3f} px); {args.reps} cameras per row")
    hdr = f"{'scene':28s} {'pts':>4s} {'cover':>6s} {'full':>8s} {'chosen':>8s} {'ratio':>6s} {'worse':>6s}  choices"
    print(hdr)
    print("-" * len(hdr))
    t0 = time.perf_counter()
    for label, n_side, tilt, extent in SCENES:
        ef, ec, cov, npts, picks, worse = [], [], [], [], {}, 0
        for _ in range(args.reps):
            P, px, Ph, pxh, cover = scene(rng, n_side, tilt, extent)
            full = calibrate_tsai(P, px, SENSOR, 320, 240)
            ch = select_tsai_model(P, px, SENSOR, 320, 240, image_size=SIZE)
            a, b = rms(full.camera, Ph, pxh), rms(ch.camera, Ph, pxh)
            ef.append(a)
            ec.append(b)
            cov.append(cover)
            npts.append(len(P))
            name = ch.model_selection["chosen"]
            picks[name] = picks.get(name, 0) + 1
            worse += b > a * 1.05
        mf, mc = float(np.mean(ef)), float(np.mean(ec))
        print(f"{label:28s} {np.mean(npts):4.0f} {100 * np.mean(cov):5.0f}% {mf:8.3f} {mc:8.3f} {mc / mf:6.2f} "
              f"{worse:6d}  " + ", ".join(f"{k} {v}" for k, v in sorted(picks.items())))
    d = willson_dir(args.willson)
    if d is None:
        print("Willson's cc_cd.dat not found (give --willson DIR): row skipped")
    else:
        data = np.loadtxt(d / "cc_cd.dat")
        P, px = data[:, :3], data[:, 3:]
        ws = SensorConstants(dx=0.023, dy=0.023, ncx=576, nfx=576)
        full = calibrate_tsai(P, px, ws, 258.0, 204.0)
        ch = select_tsai_model(P, px, ws, 258.0, 204.0)
        c = ch.model_selection["candidates"]
        line = (f"{'Willson cc_cd.dat (CV)':28s} {len(P):4d} {'':>6s} {c['full']['cv_rms_px']:8.3f} "
                f"{c[ch.model_selection['chosen']]['cv_rms_px']:8.3f} "
                f"{c[ch.model_selection['chosen']]['cv_rms_px'] / c['full']['cv_rms_px']:6.2f} {'':>6s}  "
                f"{ch.model_selection['chosen']}")
        print(line)
        if (d / "cc_cpcc.dat").is_file():
            v = np.loadtxt(d / "cc_cpcc.dat")
            shipped = TsaiCamera.from_euler(ws, v[9], v[10], v[14], v[15], v[16], v[11:14], v[6], v[7])
            print(f"  fit RMS on the points: Willson's published model {rms(shipped, P, px):.4f} px, ours full "
                  f"{full.errors['px']['rms']:.4f} px, chosen {ch.errors['px']['rms']:.4f} px")
    print(f"'worse': cameras where the chosen model's held-out RMS exceeds the full model's by > 5 %.  "
          f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
