"""Shared click parameter types of the command line.

Every float option of every ``foodvision`` command uses :class:`FiniteFloat`
(or its range form), so that ``nan``, ``inf`` and ``-inf`` are refused when the
command line is parsed, before any work or any output.  A NaN threshold compares
false with everything (``score > nan`` is never true), so it would silently label
everything one class; an infinite speed or size runs out of memory or time.
"""

from __future__ import annotations

import math
from pathlib import Path

import click

__all__ = ["FiniteFloat", "FINITE", "POSITIVE", "NONNEGATIVE", "RATE", "check_out_folder"]


class FiniteFloat(click.FloatRange):
    """A float option that must be finite (not NaN nor +-inf), optionally within a range.

    Same arguments as :class:`click.FloatRange` (``min``, ``max``, ``min_open``,
    ``max_open``, ``clamp``); with none, any finite float.  ``click.FloatRange``
    alone lets NaN through (every comparison with NaN is false) and inf through
    an open upper bound.
    """

    name = "float"

    def convert(self, value, param, ctx):
        rv = click.types.FloatParamType.convert(self, value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number (NaN and infinities are refused); "
                      "give a finite value", param, ctx)
        return super().convert(rv, param, ctx)

    def _describe_range(self) -> str:
        if self.min is None and self.max is None:
            return "finite"
        return super()._describe_range()

    def __repr__(self) -> str:
        return f"FiniteFloat({self._describe_range()})"


FINITE = FiniteFloat()
"""Any finite float (the replacement of ``type=float`` in options)."""
POSITIVE = FiniteFloat(min=0, min_open=True)
"""A finite float > 0 (sizes, pitches, speeds, times)."""
NONNEGATIVE = FiniteFloat(min=0)
"""A finite float >= 0."""
RATE = FiniteFloat(0, 1, min_open=True, max_open=True)
"""A probability strictly between 0 and 1 (false-alarm rates)."""


def check_out_folder(path, option: str = "--out") -> None:
    """Raise a :class:`click.UsageError` now, before any work, if the folder that would hold the output
    file ``path`` does not exist or is not a folder (instead of failing after the work is done)."""
    parent = Path(path).parent
    if not parent.exists():
        raise click.UsageError(f"{option} {path}: folder '{parent}' does not exist; create it first "
                               f"(mkdir -p '{parent}') or choose another {option}")
    if not parent.is_dir():
        raise click.UsageError(f"{option} {path}: '{parent}' is not a folder")
