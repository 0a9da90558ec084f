"""Dose table of the X-ray-only detector: photons per pixel and line vs recall and clean rejects.

For tube currents from 1.5 to 12 mA on the default rig (80 kV, 1 mm Be + 1 mm Al, 600 mm, 0.4 mm GOS 0.8 mm,
0.952 ms lines), prints the photon budget (:func:`foodvision.physics.photons_per_pixel_line`) and, on images
rendered with the same physics (the renderer of ``tests/xray/test_xray_xonly.py``: fillet-like tissue of 2-40 mm,
2 cortical-bone fragments of radius 1-2 mm and 2 needles 0.6-1 mm x 8-20 mm per image), the share of
fragments and needles found by ``xray detect`` and the share of clean images rejected at false-alarm rate
0.01.  Also times the detector per image against the plain alternative (a separable median background and
the isotropic filter only, ``xray_background`` + ``detect_contaminants``) and prints the ratio.

Run: ``python benchmarks/bench_dose.py [n_images]`` (default 10 clean + 10 contaminated per level).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from foodvision.physics import RigPhysics, TubeSpectrum, photons_per_pixel_line
from foodvision.xray.detection import DetectorParams, detect_contaminants
from foodvision.xray.noise import xray_background
from foodvision.xray.xonly import detect_xonly
from tests.xray.test_xray_xonly import _match, display, render


def _plain(img):
    a = -img.astype(float)
    bg = xray_background(a, np.ones(a.shape, bool), size=15)
    r = a - bg
    sd = 1.4826 * np.median(np.abs(r - np.median(r)))
    return detect_contaminants(r, np.full(r.shape, sd), np.ones(r.shape, bool), DetectorParams())


class _Boxes:
    """Detections of ``detect_contaminants`` in the shape ``_match`` reads."""

    def __init__(self, dets):
        self.detections = [{"bbox": d.bbox} for d in dets]


def main(n: int = 10) -> None:
    print(f"{'mA':>5} {'absorbed':>9} {'eq.quanta':>9} {'fragments':>10} {'needles':>8} {'clean rej':>9}   "
          f"plain: {'fragments':>9} {'needles':>8} {'clean rej':>9}")
    t_ours = t_plain = 0.0
    for ma in (1.5, 3.0, 6.0, 12.0):
        rig = RigPhysics(spectrum=TubeSpectrum(dk_kev=4.0), tube_current_ma=ma)
        flat = rig.flat_adu()
        b = photons_per_pixel_line(rig)
        frag, need, rej = [], [], 0
        pfrag, pneed, prej = [], [], 0
        for s in range(n):
            adu, truth = render(s, rig=rig)
            img = display(adu, 16, "dark", flat)
            t0 = time.perf_counter()
            res = detect_xonly(img)
            t_ours += time.perf_counter() - t0
            t0 = time.perf_counter()
            pdets, _ = _plain(img)
            t_plain += time.perf_counter() - t0
            phits, _ = _match(_Boxes(pdets), truth)
            pfrag += [h for h, (k, _, _) in zip(phits, truth) if k == "fragment"]
            pneed += [h for h, (k, _, _) in zip(phits, truth) if k == "needle"]
            hits, _ = _match(res, truth)
            frag += [h for h, (k, _, _) in zip(hits, truth) if k == "fragment"]
            need += [h for h, (k, _, _) in zip(hits, truth) if k == "needle"]
            adu, _ = render(10_000 + s, clean=True, rig=rig)
            clean = display(adu, 16, "dark", flat)
            rej += detect_xonly(clean).decision == "reject"
            prej += bool(_plain(clean)[0])
        print(f"{ma:5.1f} {b['absorbed']:9.0f} {b['equivalent_quanta']:9.0f} {np.mean(frag):10.3f} "
              f"{np.mean(need):8.3f} "
              f"{rej / n:9.3f}          {np.mean(pfrag):9.3f} {np.mean(pneed):8.3f} {prej / n:9.3f}", flush=True)
    print(f"time per image: xray detect {t_ours / (4 * n):.3f} s, plain median + isotropic filter "
          f"{t_plain / (4 * n):.3f} s, ratio {t_ours / t_plain:.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
