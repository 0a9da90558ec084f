"""Simulated line-scan walnut conveyor (section 5.5.4, fig. 5.10).

A vibratory feeder drops cracked walnut fragments onto a semi-transparent belt
lit from below; a line-scan camera above images one line per encoder tick; a
bank of air nozzles sits a known distance downstream.  :class:`SimulatedLine`
is the digital twin of that machine: it delivers the camera's stream of line
blocks (:class:`foodvision.sorter.stream.LineBlock`) and executes the fire
commands of a sorter on its simulated valves.  It also keeps the *truth* of
every fragment (subtype, position, mass), which only the accounting reads,
after the fact (:meth:`SimulatedLine.take_truth`); the sorter never sees it.

Physics and choices (every parameter of :class:`LineConfig`):

* **Geometry.**  300 mm belt at 0.2 mm/px: a 1500-pixel line.  The camera is
  triggered by the encoder every 0.2 mm of travel, so rows are square pixels
  whatever the speed; at the nominal 1 m/s that is 5000 lines/s.
* **Belt speed** varies slowly (``speed_variation``, relative, sinusoidal over
  ``speed_period_s``): the reason a sorter must time ejection by encoder count.
  Tick ``k`` is imaged at the time ``t`` solving ``x(t) = k * mm_per_px`` with
  ``x(t) = v0 (t + a (1 - cos(w t)) / w)`` (analytic, so the mapping costs no
  memory however long the run).
* **Feeder.**  Poisson arrivals, ``arrival_rate_hz`` per second (200), drawn
  per tick with the nominal line rate; position across the belt uniform with the
  fragment wholly on the belt.  A fraction ``touching_fraction`` is dropped
  against the previous fragment (the feeder's singulation failing): its outline
  touches or slightly overlaps it.  Overlapping fragments multiply their
  appearances (light crosses both).
* **Composition.**  ``shell_fraction`` of the fragments are shell (half inner
  side up, half outer), the rest meat (half light, half dark): after the
  air-lathe the stream is mostly meat.  Sizes uniform in
  [``min_size_mm``, ``max_size_mm``] (5-25 mm, 5.5.4), plus ``chip_fraction``
  chips of ``chip_size_mm`` (below 5 mm; chapter 7).
* **Appearance** from the walnut generator
  (:func:`foodvision.sim.walnut.fragment_transmittance`).  Rendering a fragment
  costs a few ms, so by default a bank of ``sprite_bank`` fragments per subtype
  is rendered once and each placement uses one in a random one of its 8
  dihedral orientations (``sprite_bank=0`` renders every fragment afresh).
  Chips are always rendered afresh.
* **Light and camera** (:class:`foodvision.sim.walnut.CameraModel`): a static
  across-width lamp profile (``camera.nonuniformity``), the fine grain of the
  moving belt (a tile of ``belt_tile_lines`` lines repeating along the belt),
  slow **illumination drift** (relative amplitude ``drift_amplitude``, period
  ``drift_period_s``), lens blur, **motion blur** over the exposure
  (``exposure_s``, default one line period: the line integrates while the belt
  moves one pixel), shot noise (Gaussian with the Poisson variance: at ~9000
  photo-electrons it is indistinguishable) and read noise, 8-bit.  Blocks are
  rendered with a few lines of overlap so that the blurs are continuous across
  block boundaries.
* **Faults** (``bad_block_rate``): a block is dropped (tick gap), dark (lamp
  glitch) or saturated, each with equal probability.
* **Valves**: the physical latency is ``valve_latency_s`` plus Gaussian jitter
  ``valve_jitter_s`` per opening and closing.

References
----------
*Machine Vision Technology for Food Quality and Safety Inspections* (dissertation), section 5.5.4 and fig. 5.10.
Blasco, J., Aleixos, N., Cubero, S., Gomez-Sanchis, J., Molto, E. (2009).
Automatic sorting of satsuma segments using computer vision and morphological
features.  Computers and Electronics in Agriculture 66(1), 1-8.
doi:10.1016/j.compag.2008.11.006 (the semi-transparent belt of fig. 5.9).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from foodvision.sim.walnut import (
    DEFAULT_CAMERA,
    GENERATOR_VERSION,
    LABEL_OF_SUBTYPE,
    CameraModel,
    fragment_transmittance,
)
from foodvision.sorter.ejector import FireCommand, NozzleBank
from foodvision.sorter.stream import LineBlock

__all__ = ["LineConfig", "FragmentTruth", "Jet", "SimulatedLine", "LINE_VERSION"]

#: Version of the line simulator (part of the default model's cache key).
LINE_VERSION = "1.0"

_FAULTS = ("dropped", "dark", "saturated")


@dataclass(frozen=True)
class LineConfig:
    """Parameters of the simulated conveyor (see the module docstring for the physics).

    Parameters
    ----------
    belt_width_mm : float
        Imaged belt width, mm (300).
    mm_per_px : float
        Pixel size across the belt and belt travel per encoder tick, mm (0.2).
    belt_speed_m_s : float
        Nominal belt speed, m/s (1).
    speed_variation : float
        Relative amplitude of the slow speed variation (0.02).
    speed_period_s : float
        Its period, s.
    arrival_rate_hz : float
        Mean fragments per second from the feeder (200).
    shell_fraction : float
        Fraction of shell fragments (0.25).
    touching_fraction : float
        Fraction of fragments dropped touching the previous one (0.05).
    chip_fraction : float
        Fraction of chips smaller than 5 mm (0.03).
    min_size_mm, max_size_mm : float
        Equal-area diameter range of ordinary fragments, mm (5, 25).
    chip_size_mm : (float, float)
        Equal-area diameter range of chips, mm.
    difficulty : float
        Passed to the walnut generator.
    exposure_s : float or None
        Exposure of one line, s; None = one nominal line period.
    drift_amplitude : float
        Relative amplitude of the illumination drift (0.05).
    drift_period_s : float
        Its period, s.
    block_lines : int
        Lines per block delivered by the camera (128 = 25.6 ms at 1 m/s).
    nozzle_distance_mm : float
        Camera line to nozzle line, mm (150).
    n_nozzles : int
        Nozzles across the belt (64, 4.7 mm pitch).
    valve_latency_s : float
        Nominal valve latency, s (0.010).
    valve_jitter_s : float
        Std of the physical latency around the nominal, s.
    bad_block_rate : float
        Probability that a block is faulty.
    sprite_bank : int
        Fragments rendered per subtype and reused (0 = render every fragment).
    belt_tile_lines : int
        Length of the belt-grain tile, lines.
    meat_density_g_mm3 : float
        Density of walnut kernel used for the mass of meat, g/mm^3 (0.65 g/cm^3,
        oil-rich kernel tissue), with mass = density * area * 0.8 * thickness
        (the factor for the tapered edges).
    camera : CameraModel
    """

    belt_width_mm: float = 300.0
    mm_per_px: float = 0.2
    belt_speed_m_s: float = 1.0
    speed_variation: float = 0.02
    speed_period_s: float = 3.0
    arrival_rate_hz: float = 200.0
    shell_fraction: float = 0.25
    touching_fraction: float = 0.05
    chip_fraction: float = 0.03
    min_size_mm: float = 5.0
    max_size_mm: float = 25.0
    chip_size_mm: tuple[float, float] = (2.0, 4.5)
    difficulty: float = 1.0
    exposure_s: float | None = None
    drift_amplitude: float = 0.05
    drift_period_s: float = 8.0
    block_lines: int = 128
    nozzle_distance_mm: float = 150.0
    n_nozzles: int = 64
    valve_latency_s: float = 0.010
    valve_jitter_s: float = 0.0005
    bad_block_rate: float = 0.0
    sprite_bank: int = 64
    belt_tile_lines: int = 512
    meat_density_g_mm3: float = 0.65e-3
    camera: CameraModel = DEFAULT_CAMERA

    def __post_init__(self) -> None:
        def pos(name: str, strict: bool = True) -> None:
            v = getattr(self, name)
            try:
                ok = math.isfinite(float(v)) and (float(v) > 0 if strict else float(v) >= 0)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"LineConfig.{name} must be {'> 0' if strict else '>= 0'} and finite, got {v!r}")

        for n in ("belt_width_mm", "mm_per_px", "belt_speed_m_s", "speed_period_s", "arrival_rate_hz",
                  "min_size_mm", "max_size_mm", "drift_period_s", "nozzle_distance_mm", "meat_density_g_mm3"):
            pos(n)
        for n in ("speed_variation", "drift_amplitude", "valve_latency_s", "valve_jitter_s", "difficulty"):
            pos(n, strict=False)
        for n in ("shell_fraction", "touching_fraction", "chip_fraction", "bad_block_rate"):
            v = getattr(self, n)
            if not 0 <= v <= 1:
                raise ValueError(f"LineConfig.{n} must be a fraction in [0, 1], got {v!r}")
        if self.speed_variation >= 0.5:
            raise ValueError("LineConfig.speed_variation must be < 0.5 (the belt never stops), "
                             f"got {self.speed_variation}")
        if self.max_size_mm < self.min_size_mm:
            raise ValueError(f"LineConfig.max_size_mm ({self.max_size_mm}) must be >= min_size_mm ({self.min_size_mm})")
        if self.max_size_mm * 1.8 >= self.belt_width_mm:
            raise ValueError("LineConfig.belt_width_mm must be well above max_size_mm: fragments must fit on the belt")
        for n in ("block_lines", "n_nozzles", "belt_tile_lines"):
            v = getattr(self, n)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"LineConfig.{n} must be a positive integer, got {v!r}")
        if not isinstance(self.sprite_bank, (int, np.integer)) or self.sprite_bank < 0:
            raise ValueError(f"LineConfig.sprite_bank must be an integer >= 0, got {self.sprite_bank!r}")
        if self.exposure_s is not None:
            pos("exposure_s")

    @property
    def width_px(self) -> int:
        """Pixels per camera line."""
        return int(round(self.belt_width_mm / self.mm_per_px))

    @property
    def line_rate_hz(self) -> float:
        """Nominal lines (ticks) per second."""
        return self.belt_speed_m_s * 1000.0 / self.mm_per_px

    @property
    def nozzle_distance_ticks(self) -> int:
        return int(round(self.nozzle_distance_mm / self.mm_per_px))

    def nozzle_bank(self, **overrides: Any) -> NozzleBank:
        """The machine's published nozzle geometry (what a sorter is configured with)."""
        kw = dict(width_px=self.width_px, n_nozzles=self.n_nozzles, distance_ticks=self.nozzle_distance_ticks,
                  valve_latency_s=self.valve_latency_s)
        kw.update(overrides)
        return NozzleBank(**kw)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["camera"] = asdict(self.camera)
        d["chip_size_mm"] = list(self.chip_size_mm)
        return d


@dataclass
class FragmentTruth:
    """Simulator truth of one fragment (for the accounting only).

    ``tick0..tick1`` and ``col0..col1`` are its extent on the belt (encoder
    ticks at the camera line, columns); ``centroid`` its (tick, col) centre of
    mass; ``cluster`` the id of the first fragment of a touching group (its own
    id when alone).
    """

    id: int
    subtype: str
    label: str
    tick0: int
    tick1: int
    col0: int
    col1: int
    centroid: tuple[float, float]
    area_px: int
    size_mm: float
    mass_g: float
    cluster: int
    chip: bool = False
    sprite: str = ""


@dataclass
class Jet:
    """Air actually blown by the simulated valves for one command.

    ``tick_on..tick_off`` are the encoder counts at which air is on at the
    nozzle line (after the physical latency); ``executed`` is False for a
    command that reached the controller after its open tick.
    """

    command: FireCommand
    tick_on: float
    tick_off: float
    col_lo: float
    col_hi: float
    executed: bool


@dataclass
class _Placement:
    truth: FragmentTruth
    row0: int          # global tick of the sprite's first row
    c0: int            # column of the sprite's first column
    app: np.ndarray    # float32 appearance (1 outside), sprite frame


class SimulatedLine:
    """Digital twin of the line-scan walnut conveyor.

    Parameters
    ----------
    config : LineConfig, optional
    seed : int
        Seed of every random draw (feeder, sprites, noise, faults, valves).

    Examples
    --------
    >>> line = SimulatedLine(LineConfig(arrival_rate_hz=50, sprite_bank=4), seed=0)
    >>> blocks = list(line.blocks(0.05))
    >>> blocks[0].image.shape, blocks[0].image.dtype
    ((128, 1500), dtype('uint8'))
    """

    def __init__(self, config: LineConfig | None = None, seed: int = 0) -> None:
        self.config = config or LineConfig()
        if not isinstance(self.config, LineConfig):
            raise TypeError(f"config must be a LineConfig, got {type(self.config).__name__}")
        self.seed = int(seed)
        ss = np.random.SeedSequence(self.seed)
        s_feed, s_sprite, s_noise, s_fault, s_valve, s_static = ss.spawn(6)
        self._rng_feed = np.random.default_rng(s_feed)
        self._rng_sprite = np.random.default_rng(s_sprite)
        self._rng_noise = np.random.default_rng(s_noise)
        self._rng_fault = np.random.default_rng(s_fault)
        self._rng_valve = np.random.default_rng(s_valve)
        c = self.config
        W = c.width_px
        rs = np.random.default_rng(s_static)
        cam = c.camera
        # static lamp profile across the width: smooth random + a gentle fall-off to the edges
        x = np.linspace(-1, 1, W)
        smooth = cv2.GaussianBlur(rs.standard_normal((1, W)).astype(np.float32), (0, 0), sigmaX=W / 12)
        smooth = (smooth - smooth.mean()) / max(float(smooth.std()), 1e-9)
        self._profile = (cam.background_dn * (1 + cam.nonuniformity * smooth[0] - 0.5 * cam.nonuniformity * x ** 2)
                         ).astype(np.float32)
        self._belt_tile = (1.0 + cam.film_grain * rs.standard_normal((c.belt_tile_lines, W))).astype(np.float32)
        self._belt_tile = cv2.GaussianBlur(self._belt_tile, (0, 0), 0.8)
        g = self._belt_tile - 1.0
        self._belt_tile = (1.0 + g * (cam.film_grain / max(float(g.std()), 1e-9))).astype(np.float32)
        self._drift_phase = float(rs.uniform(0, 2 * np.pi))
        self._bank: dict[str, list[tuple[np.ndarray, np.ndarray, float, float]]] = {}
        self._pending: list[_Placement] = []      # placed on the belt, not yet fully imaged
        self._truth: deque[FragmentTruth] = deque()
        self._next_id = 0
        self._feed_tick = 0                       # feeder has placed fragments up to this tick
        self._tick = 0                            # next tick to image
        self._block_index = 0
        self._pad = 3
        self._prev: _Placement | None = None
        self.render_seconds = 0.0
        self.faults: list[tuple[int, int, str]] = []
        self.feeding = True

    def stop_feeder(self) -> None:
        """Stop the feeder: no more fragments are dropped; the belt runs on (see :attr:`empty`)."""
        self.feeding = False

    @property
    def empty(self) -> bool:
        """True when every fragment on the belt has been imaged completely."""
        return not self._pending

    # ------------------------------------------------------------------ time
    @property
    def ticks_per_s(self) -> float:
        return self.config.line_rate_hz

    def _x_mm(self, t: np.ndarray | float) -> np.ndarray | float:
        c = self.config
        w = 2 * np.pi / c.speed_period_s
        v0 = c.belt_speed_m_s * 1000.0
        return v0 * (t + c.speed_variation * (1 - np.cos(w * t)) / w)

    def time_of_tick(self, tick: np.ndarray | float) -> np.ndarray | float:
        """Time (s) at which the belt has moved ``tick`` encoder ticks (Newton on the analytic travel)."""
        c = self.config
        x = np.asarray(tick, dtype=np.float64) * c.mm_per_px
        v0 = c.belt_speed_m_s * 1000.0
        w = 2 * np.pi / c.speed_period_s
        t = x / v0
        for _ in range(6):
            f = self._x_mm(t) - x
            fp = v0 * (1 + c.speed_variation * np.sin(w * t))
            t = t - f / fp
        return t if np.ndim(tick) else float(t)

    def tick_at_time(self, t: np.ndarray | float) -> np.ndarray | float:
        """Encoder count (fractional) at time ``t`` (s)."""
        return self._x_mm(t) / self.config.mm_per_px

    def speed_m_s(self, t: float) -> float:
        c = self.config
        return c.belt_speed_m_s * (1 + c.speed_variation * math.sin(2 * math.pi * t / c.speed_period_s))

    # ------------------------------------------------------------------ feeder
    def _sprite(self, subtype: str, chip: bool) -> tuple[np.ndarray, np.ndarray, float, float, str]:
        c = self.config
        rng = self._rng_sprite
        bank = self._bank.setdefault(subtype, [])
        if chip or c.sprite_bank == 0 or len(bank) < c.sprite_bank:
            size = float(rng.uniform(*c.chip_size_mm)) if chip else float(rng.uniform(c.min_size_mm, c.max_size_mm))
            app, mask, info = fragment_transmittance(rng, subtype, size, c.mm_per_px, c.difficulty, margin_px=2,
                                                     return_info=True)
            ys, xs = np.nonzero(mask)
            y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
            sp = (np.ascontiguousarray(app[y0:y1, x0:x1]), np.ascontiguousarray(mask[y0:y1, x0:x1]),
                  size, float(info["thickness_mm"]))
            key = ""
            if not chip and c.sprite_bank > 0:
                key = f"{subtype}:{len(bank)}"
                bank.append(sp)
        else:
            j = int(rng.integers(len(bank)))
            sp, key = bank[j], f"{subtype}:{j}"
        app, mask, size, thick = sp
        k = int(rng.integers(8))
        app, mask = np.rot90(app, k % 4), np.rot90(mask, k % 4)
        if k >= 4:
            app, mask = app[:, ::-1], mask[:, ::-1]
        return np.ascontiguousarray(app), np.ascontiguousarray(mask), size, thick, key

    def _place_one(self, tick_c: float) -> None:
        c = self.config
        rng = self._rng_feed
        shell = rng.random() < c.shell_fraction
        subtype = ("shell_inner" if rng.random() < 0.5 else "shell_outer") if shell else \
            ("light_meat" if rng.random() < 0.5 else "dark_meat")
        chip = rng.random() < c.chip_fraction
        app, mask, size, thick, sprite = self._sprite(subtype, chip)
        h, w = mask.shape
        W = c.width_px
        touching = self._prev is not None and rng.random() < c.touching_fraction
        if touching:
            p = self._prev
            pr = 0.5 * math.sqrt(p.truth.area_px * 4 / math.pi)
            r = 0.5 * math.sqrt(mask.sum() * 4 / math.pi)
            ang = rng.uniform(0, 2 * np.pi)
            d = 0.95 * (pr + r)
            rc = p.truth.centroid[0] + d * math.sin(ang)
            cc = p.truth.centroid[1] + d * math.cos(ang)
            cluster = p.truth.cluster
        else:
            # the feeder singulates: try a few positions across the belt clear of the fragments nearby
            rc = tick_c
            gap = 1.0 / c.mm_per_px
            for _ in range(12):
                cc = rng.uniform(w / 2 + 2, W - w / 2 - 2)
                r0_, c0_ = rc - h / 2 - gap, cc - w / 2 - gap
                r1_, c1_ = rc + h / 2 + gap, cc + w / 2 + gap
                if not any(q.row0 < r1_ and q.row0 + q.app.shape[0] > r0_ and q.c0 < c1_ and
                           q.c0 + q.app.shape[1] > c0_ for q in self._pending[-40:]):
                    break
            cluster = self._next_id
        c0 = int(round(cc - w / 2))
        c0 = min(max(c0, 1), W - w - 1)
        row0 = int(round(rc - h / 2))
        row0 = max(row0, self._tick + self._pad + 1)   # never place under lines already imaged
        ys, xs = np.nonzero(mask)
        area = int(ys.size)
        mass = c.meat_density_g_mm3 * area * c.mm_per_px ** 2 * 0.8 * thick if LABEL_OF_SUBTYPE[subtype] == "meat" \
            else 0.0
        truth = FragmentTruth(self._next_id, subtype, LABEL_OF_SUBTYPE[subtype], row0, row0 + h - 1, c0, c0 + w - 1,
                              (row0 + float(ys.mean()), c0 + float(xs.mean())), area, size, mass, cluster, chip,
                              sprite)
        if touching:
            self._prev.truth.cluster = cluster
        self._next_id += 1
        pl = _Placement(truth, row0, c0, app)
        self._pending.append(pl)
        self._truth.append(truth)
        self._prev = pl

    def _feed_until(self, tick: int) -> None:
        """Place every fragment whose arrival tick is below ``tick``."""
        lam = self.config.arrival_rate_hz / self.config.line_rate_hz   # arrivals per tick
        rng = self._rng_feed
        while self.feeding and self._feed_tick < tick:
            self._feed_tick += rng.exponential(1.0 / lam)
            self._place_one(self._feed_tick)

    # ------------------------------------------------------------------ camera
    def _motion_kernel(self, t: float) -> np.ndarray:
        c = self.config
        exposure = c.exposure_s if c.exposure_s is not None else 1.0 / c.line_rate_hz
        L = exposure * self.speed_m_s(t) * 1000.0 / c.mm_per_px      # blur length, lines
        m = int(math.ceil(L / 2 + 1))
        s = (np.arange(64) + 0.5) / 64 * L - L / 2                     # sub-exposure shifts
        k = np.arange(-m, m + 1)
        wts = np.clip(1 - np.abs(k[:, None] - s[None, :]), 0, None).mean(axis=1)
        return (wts / wts.sum()).astype(np.float32).reshape(-1, 1)

    def _render(self, tick0: int, n: int) -> np.ndarray:
        c = self.config
        W = c.width_px
        pad = self._pad
        r0, r1 = tick0 - pad, tick0 + n + pad            # rows [r0, r1)
        app = np.ones((r1 - r0, W), np.float32)
        keep = []
        for pl in self._pending:
            h, w = pl.app.shape
            a0, a1 = max(pl.row0, r0), min(pl.row0 + h, r1)
            if a0 < a1:
                app[a0 - r0:a1 - r0, pl.c0:pl.c0 + w] *= pl.app[a0 - pl.row0:a1 - pl.row0]
            if pl.row0 + h > r1 - 2 * pad:                 # still needed by the next block (with its overlap)
                keep.append(pl)
        self._pending = keep
        t_mid = float(self.time_of_tick(tick0 + n / 2))
        cam = c.camera
        drift = 1.0 + c.drift_amplitude * np.sin(2 * np.pi * self.time_of_tick(np.arange(r0, r1)) / c.drift_period_s
                                                 + self._drift_phase)
        tile_rows = np.arange(r0, r1) % c.belt_tile_lines
        rad = app * self._belt_tile[tile_rows] * self._profile[None, :] * drift.astype(np.float32)[:, None]
        if cam.lens_sigma_px > 0.25:
            rad = cv2.GaussianBlur(rad, (0, 0), cam.lens_sigma_px, borderType=cv2.BORDER_REFLECT)
        rad = cv2.filter2D(rad, -1, self._motion_kernel(t_mid), borderType=cv2.BORDER_REFLECT)
        rad = rad[pad:pad + n]
        sigma = np.sqrt(np.clip(rad, 0, None) / cam.full_well_dn + cam.read_noise_dn ** 2)
        dn = rad + sigma * self._rng_noise.standard_normal(rad.shape, dtype=np.float32)
        return np.clip(np.rint(dn), 0, 255).astype(np.uint8)

    def next_block(self) -> LineBlock | None:
        """Image the next ``block_lines`` lines; None only when a fault drops the block (ticks still advance)."""
        import time as _time

        t0 = _time.perf_counter()
        c = self.config
        n = c.block_lines
        tick0 = self._tick
        self._feed_until(tick0 + n + 200)   # fragments arriving within the next block (and overlap)
        img = self._render(tick0, n)
        self._tick = tick0 + n
        idx = self._block_index
        self._block_index += 1
        fault = None
        if c.bad_block_rate > 0 and self._rng_fault.random() < c.bad_block_rate:
            fault = _FAULTS[int(self._rng_fault.integers(len(_FAULTS)))]
            self.faults.append((tick0, tick0 + n - 1, fault))
            if fault == "dark":
                img = (img // 16).astype(np.uint8)
            elif fault == "saturated":
                img = np.full_like(img, 255)
        self.render_seconds += _time.perf_counter() - t0
        if fault == "dropped":
            return None
        return LineBlock(tick0, img, float(self.time_of_tick(tick0 + n - 1)), idx)

    def blocks(self, seconds: float) -> Iterator[LineBlock]:
        """Yield the blocks of ``seconds`` of belt at the nominal line rate (dropped blocks are skipped)."""
        n_blocks = int(math.ceil(float(seconds) * self.config.line_rate_hz / self.config.block_lines))
        for _ in range(n_blocks):
            b = self.next_block()
            if b is not None:
                yield b

    @property
    def imaged_ticks(self) -> int:
        """Ticks imaged so far."""
        return self._tick

    # ------------------------------------------------------------------ truth and valves
    def take_truth(self, before_tick: int | None = None) -> list[FragmentTruth]:
        """Remove and return the truth of fragments whose last line is before ``before_tick``
        (all imaged ones if None).  For the accounting only."""
        limit = self._tick if before_tick is None else min(int(before_tick), self._tick)
        out = []
        keep: deque[FragmentTruth] = deque()
        while self._truth:
            f = self._truth.popleft()
            if f.tick1 < limit:
                out.append(f)
            else:
                keep.append(f)
        self._truth = keep
        return out

    def execute(self, commands: list[FireCommand]) -> list[Jet]:
        """Run fire commands on the simulated valves; return the air actually blown.

        The controller executes a command when the encoder reaches its open tick
        (a command issued later is not executed); the valve opens and closes
        after the physical latency (nominal plus jitter), i.e. at the tick the
        belt has reached by then.
        """
        c = self.config
        bank = self.config.nozzle_bank()
        jets = []
        for cmd in commands:
            lat = c.valve_latency_s + c.valve_jitter_s * self._rng_valve.standard_normal(2)
            t_open = self.time_of_tick(cmd.open_tick) + max(lat[0], 0.0)
            t_close = self.time_of_tick(cmd.close_tick) + max(lat[1], 0.0)
            on, off = float(self.tick_at_time(t_open)), float(self.tick_at_time(t_close))
            lo = bank.nozzle_span(cmd.nozzle0)[0]
            hi = bank.nozzle_span(cmd.nozzle1)[1]
            jets.append(Jet(cmd, on, off, lo, hi, not cmd.late))
        return jets

    def describe(self) -> dict[str, Any]:
        return {"line_version": LINE_VERSION, "generator_version": GENERATOR_VERSION, "seed": self.seed,
                "config": self.config.to_dict()}
