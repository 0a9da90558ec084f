"""Air-nozzle bank and ejection scheduling by encoder count.

The clock of the sorter is the belt encoder, not wall time (``docs/conventions.md``,
"Encoder and time"): one tick is one camera line, i.e. ``mm_per_px`` of belt
travel.  A belt point imaged at tick ``k`` passes under the nozzle line at tick
``k + distance_ticks`` whatever the belt speed; only the valve latency, a
duration in seconds, needs the speed, and the scheduler converts it with the
belt speed *measured from the encoder* (ticks per second of the recent blocks).

A fire command for an object imaged over ticks ``[k0, k1]`` and columns
``[c0, c1]`` opens the nozzles whose span meets ``[c0 - col_margin, c1 + col_margin]``
with

    open_tick  = k0 + distance_ticks - margin_ticks - latency_ticks
    close_tick = k1 + distance_ticks + margin_ticks - latency_ticks

so that, after the valve latency, the air is on from ``margin_ticks`` before the
object's leading edge reaches the nozzles to ``margin_ticks`` after its
trailing edge has passed.  The ejector controller executes a command when the
encoder count reaches ``open_tick``; a command that arrives later than that is
*late* and never executed as such (see :class:`foodvision.sorter.pipeline.WalnutSorter`
for the fail-safe handling of late decisions).

References
----------
Pearson, T. C. (2009).  Hardware-based image processing for high-speed
inspection of grains.  Computers and Electronics in Agriculture 69(1), 12-18.
doi:10.1016/j.compag.2009.06.007 (ejection timed from the encoder of a
high-speed sorter).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from foodvision._validation import check_positive

__all__ = ["NozzleBank", "FireCommand", "EjectorScheduler", "TickClock"]


@dataclass(frozen=True)
class NozzleBank:
    """Geometry and timing of the bank of air nozzles across the belt.

    Parameters
    ----------
    width_px : int
        Belt width imaged by the line camera, in pixels (1500 for 300 mm at 0.2 mm/px).
    n_nozzles : int
        Nozzles evenly spaced across the width; nozzle ``i`` covers columns
        ``[i * width_px / n_nozzles, (i + 1) * width_px / n_nozzles)``.
    distance_ticks : int
        Distance from the camera line to the nozzle line along the belt, in
        encoder ticks (camera lines).
    valve_latency_s : float
        Time from the command to air at the belt (and from the close command to
        air off), seconds.  10 ms by default (a typical fast solenoid valve).
    margin_ticks : int
        Air on this many ticks before the leading edge and after the trailing
        edge of the object (covers latency jitter and the speed estimate's
        error): 12 ticks = 2.4 mm = 2.4 ms at 1 m/s, four standard deviations of
        a 0.5 ms valve jitter plus the speed estimate's error over the latency.
    col_margin_px : int
        Columns added either side of the object before choosing nozzles.
    """

    width_px: int = 1500
    n_nozzles: int = 64
    distance_ticks: int = 750
    valve_latency_s: float = 0.010
    margin_ticks: int = 12
    col_margin_px: int = 4

    def __post_init__(self) -> None:
        for name in ("width_px", "n_nozzles", "distance_ticks"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"NozzleBank.{name} must be a positive integer, got {v!r}")
        for name in ("margin_ticks", "col_margin_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"NozzleBank.{name} must be a non-negative integer, got {v!r}")
        check_positive(self.valve_latency_s, "NozzleBank.valve_latency_s", strict=False)
        if self.n_nozzles > self.width_px:
            raise ValueError(f"NozzleBank.n_nozzles ({self.n_nozzles}) must not exceed width_px ({self.width_px})")

    @property
    def pitch_px(self) -> float:
        """Width covered by one nozzle, pixels."""
        return self.width_px / self.n_nozzles

    def nozzle_span(self, nozzle: int) -> tuple[float, float]:
        """Columns ``[lo, hi)`` (pixel edges, origin at pixel centre -> edge at -0.5) covered by ``nozzle``."""
        return nozzle * self.pitch_px - 0.5, (nozzle + 1) * self.pitch_px - 0.5

    def nozzles_for(self, col0: float, col1: float) -> tuple[int, int]:
        """First and last nozzle (inclusive) covering columns ``col0..col1`` plus the column margin."""
        lo = max(col0 - self.col_margin_px, 0.0)
        hi = min(col1 + self.col_margin_px, self.width_px - 1.0)
        n0 = int(np.floor((lo + 0.5) / self.pitch_px))
        n1 = int(np.floor((hi + 0.5) / self.pitch_px))
        return max(0, min(n0, self.n_nozzles - 1)), max(0, min(n1, self.n_nozzles - 1))

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class FireCommand:
    """One command to the ejector controller.

    Attributes
    ----------
    fragment_id : int
        Pipeline object id (-1 for a region reject of a bad block).
    nozzle0, nozzle1 : int
        Nozzles to open, inclusive.
    open_tick, close_tick : int
        Encoder counts at which the valves are commanded open and closed.
    issued_tick : float
        Encoder count (virtual clock of the pipeline) at which the command
        reached the controller.
    reason : str
        ``"shell"``, a fail-safe reason, or ``"region"``.
    """

    fragment_id: int
    nozzle0: int
    nozzle1: int
    open_tick: int
    close_tick: int
    issued_tick: float
    reason: str = "shell"

    @property
    def late(self) -> bool:
        """True if the command reached the controller after its open tick."""
        return self.issued_tick > self.open_tick


class TickClock:
    """Belt speed in ticks per second, measured from block timestamps.

    Keeps a running estimate from the encoder (ticks) and the acquisition
    timestamps (seconds) of the recent blocks; never from the simulator's speed.

    Parameters
    ----------
    nominal_ticks_per_s : float
        Used until two blocks have been seen.
    smoothing : float
        Weight of the newest block in the exponential average (0 < s <= 1).
    """

    def __init__(self, nominal_ticks_per_s: float, smoothing: float = 0.3) -> None:
        self.rate = check_positive(nominal_ticks_per_s, "nominal_ticks_per_s")
        if not 0 < smoothing <= 1:
            raise ValueError(f"smoothing must be in (0, 1], got {smoothing!r}")
        self.smoothing = float(smoothing)
        self._last: tuple[float, float] | None = None

    def update(self, tick: float, t_s: float) -> float:
        """Feed the (tick, time) of a block's last line; return the current rate."""
        if self._last is not None:
            dk, dt = tick - self._last[0], t_s - self._last[1]
            if dk > 0 and dt > 0:
                self.rate += self.smoothing * (dk / dt - self.rate)
        self._last = (float(tick), float(t_s))
        return self.rate

    def time_at(self, tick: float) -> float:
        """Extrapolated camera time (s) of ``tick`` from the last point and the rate (NaN before any point)."""
        if self._last is None:
            return float("nan")
        return self._last[1] + (float(tick) - self._last[0]) / self.rate

    def reset(self) -> None:
        """Forget the last point (after an encoder gap) but keep the rate."""
        self._last = None


class EjectorScheduler:
    """Turn a reject of an object at known ticks and columns into a :class:`FireCommand`.

    Parameters
    ----------
    bank : NozzleBank

    Examples
    --------
    >>> bank = NozzleBank(width_px=1500, n_nozzles=64, distance_ticks=750, valve_latency_s=0.01, margin_ticks=5)
    >>> cmd = EjectorScheduler(bank).command(3, 1000, 1060, 700, 760, ticks_per_s=5000.0, issued_tick=1100.0)
    >>> (cmd.open_tick, cmd.close_tick, cmd.nozzle0, cmd.nozzle1)
    (1695, 1765, 29, 32)
    """

    def __init__(self, bank: NozzleBank) -> None:
        if not isinstance(bank, NozzleBank):
            raise TypeError(f"bank must be a NozzleBank, got {type(bank).__name__}")
        self.bank = bank

    def latency_ticks(self, ticks_per_s: float) -> int:
        """Valve latency in ticks at the measured belt speed (rounded)."""
        return int(round(self.bank.valve_latency_s * check_positive(ticks_per_s, "ticks_per_s")))

    def command(self, fragment_id: int, tick0: int, tick1: int, col0: float, col1: float, *,
                ticks_per_s: float, issued_tick: float, reason: str = "shell") -> FireCommand:
        """Fire command for an object imaged over ticks ``tick0..tick1`` and columns ``col0..col1``.

        Parameters
        ----------
        fragment_id : int
        tick0, tick1 : int
            First and last encoder tick (camera line) of the object.
        col0, col1 : float
            First and last column of the object, pixels.
        ticks_per_s : float
            Belt speed measured from the encoder, ticks per second.
        issued_tick : float
            Virtual encoder count at which the command is issued.
        reason : str

        Returns
        -------
        FireCommand
        """
        if tick1 < tick0:
            raise ValueError(f"tick1 ({tick1}) must be >= tick0 ({tick0})")
        lat = self.latency_ticks(ticks_per_s)
        b = self.bank
        n0, n1 = b.nozzles_for(col0, col1)
        return FireCommand(int(fragment_id), n0, n1,
                           int(tick0) + b.distance_ticks - b.margin_ticks - lat,
                           int(tick1) + b.distance_ticks + b.margin_ticks - lat,
                           float(issued_tick), reason)

    def region(self, tick0: int, tick1: int, *, ticks_per_s: float, issued_tick: float,
               reason: str = "region") -> FireCommand:
        """Fire every nozzle over ticks ``tick0..tick1`` (fail-safe for a bad or missing block)."""
        cmd = self.command(-1, tick0, tick1, 0, self.bank.width_px - 1, ticks_per_s=ticks_per_s,
                           issued_tick=issued_tick, reason=reason)
        return FireCommand(-1, 0, self.bank.n_nozzles - 1, cmd.open_tick, cmd.close_tick, cmd.issued_tick, reason)
