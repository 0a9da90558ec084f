"""Benchmark of the laser-sheet registration delay: its cost in the streaming inspector.

Simulates a fillet pass with the twin's laser sheet misaligned (1.5 mm, 3 mrad, -2 mrad; in memory),
then times, in the same run:

* the registration alone: :class:`foodvision.xray.range.SheetRegistration` streamed over the blocks
  (LUTs with the tick-offset table, per-column resampling along the belt, fusion), against
* the plain implementation a user would otherwise write: per camera and column, ``np.interp`` of
  the (u', D) samples at the X-ray ticks from their ticks ``k + tau`` (whole pass at once, not a
  stream), then the same fusion;
* the whole inspector with and without the delay (real-time factor at 0.42 m/s, 0.4 mm pitch).

Run: ``python benchmarks/bench_sheet_delay.py [n_fillets]``.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits


def plain_register(mapper, rows_by_cam):
    """Per-column ``np.interp`` along the belt over the whole pass, then the fusion."""
    samples = {}
    T = None
    for name, rows in rows_by_cam.items():
        u, d, tau = mapper.map_camera_delay(name, rows)
        T = u.shape[0]
        j = np.arange(T, dtype=float)
        ou = np.full(u.shape, np.nan)
        od = np.full(u.shape, np.nan)
        for c in range(u.shape[1]):
            ok = np.isfinite(u[:, c]) & np.isfinite(d[:, c]) & np.isfinite(tau[:, c])
            if ok.sum() < 2:
                continue
            s = np.nonzero(ok)[0] + tau[ok, c]
            inside = (j >= s[0]) & (j <= s[-1])
            ou[inside, c] = np.interp(j[inside], s, u[ok, c])
            od[inside, c] = np.interp(j[inside], s, d[ok, c])
        samples[name] = (ou, od)
    return mapper.fuse(samples, n_lines=T)


def main(n_fillets: int = 12) -> None:
    from foodvision.sim.poultry import iter_fillet_pass, make_layout
    from foodvision.sim.rig import LaserSpec, default_rig
    from foodvision.xray.pipeline import Inspector
    from foodvision.xray.range import RangeMapper, SheetRegistration
    from foodvision.xray.source import IterSource

    rig = dataclasses.replace(default_rig(), laser=LaserSpec(offset_mm=1.5, tilt_x=3e-3, tilt_y=-2e-3))
    m_delay = RangeMapper.from_rig(rig.truth())
    m_none = RangeMapper.from_rig(rig.truth(), sheet_delay=False)
    lay = make_layout(np.random.default_rng(0), n_fillets, belt_x_range=tuple(rig.belt_x_range))
    t0 = time.perf_counter()
    blocks = list(iter_fillet_pass(lay, rig, seed=1, block=256))
    sim_s = time.perf_counter() - t0
    rows = [{c: p[0].astype(np.float64) for c, p in b["profiles"].items()} for b in blocks[1:]]
    # warm the compiled kernels (numba cache) outside the timings
    SheetRegistration(m_delay).register({c: r[:8] for c, r in rows[0].items()})
    t0 = time.perf_counter()
    reg = SheetRegistration(m_delay)
    for b, r in zip(blocks[1:], rows):
        reg.push(b["k0"], b["k1"], r)
    reg.flush()
    t_reg = time.perf_counter() - t0
    whole = {c: np.concatenate([r[c] for r in rows]) for c in rows[0]}
    t0 = time.perf_counter()
    plain_register(m_delay, whole)
    t_plain = time.perf_counter() - t0
    n = lay.n_ticks
    line_s = n * rig.pitch_mm / 1000.0 / 0.42
    print(f"fillets {n_fillets}, ticks {n} ({line_s:.1f} s of line at 0.42 m/s); simulated in {sim_s:.1f} s; "
          f"lead {reg.lead} ticks, back {reg.back}")
    print(f"registration (stream): {t_reg:.2f} s = {1e3 * t_reg / n:.3f} ms/tick")
    print(f"plain per-column np.interp (whole pass): {t_plain:.2f} s = {1e3 * t_plain / n:.3f} ms/tick")
    print(f"ratio plain / project: {t_plain / t_reg:.1f}x")
    for name, m in (("with the delay", m_delay), ("without the delay", m_none)):
        src = IterSource(iter(blocks), n)
        insp = Inspector(m, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900)
        t0 = time.perf_counter()
        res = list(insp.run(src))
        wall = time.perf_counter() - t0
        print(f"inspector {name}: {wall:.2f} s = {1e3 * wall / n:.3f} ms/tick -> realtime_factor "
              f"{line_s / wall:.2f}; products {len(res)}, rejected {sum(r.decision == 'reject' for r in res)}")


if __name__ == "__main__":
    with threadpool_limits(1):
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 12)
