"""The tick block: the unit of work of the streaming inspector, a run of consecutive encoder ticks.

A source (:mod:`foodvision.xray.source`) cuts a product pass into blocks; the inspector
(:meth:`foodvision.xray.pipeline.Inspector.feed`) consumes them one at a time, so its memory does not
grow with the pass.  A block carries the raw X-ray lines of its ticks and, for the range, one of three
kinds of CCD data: the smart camera's stripe profile (``profiles``), raw column windows around the
stripe (``windows``) or full frames (``frames``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = ["TickBlock", "as_tick_block"]


@dataclass(frozen=True, eq=False)
class TickBlock:
    """X-ray lines and CCD data of the encoder ticks ``k0 <= k < k1``.

    Only one of ``profiles``, ``windows`` and ``frames`` is read (in that order: the first that is
    non-empty).  A camera whose value is None gave no data for the whole block; a missing tick of one
    camera is a NaN row (profiles) or a None frame.

    Attributes
    ----------
    k0, k1 : int
        Tick range ``[k0, k1)``, relative to the start of the segment or stream; ``k1 >= k0``.
    xray : ndarray of uint16, shape (k1 - k0, n_pixels), or None
        Raw detector lines (grey levels, before flat-fielding).  A row of zeros marks a dropped line;
        None: every line of the block is missing.
    profiles : dict[str, tuple of (ndarray, ndarray)] or None
        ``{camera: (row, amp)}``: the stripe's sub-pixel CCD row per column, float, shape
        ``(k1 - k0, cols)`` (CCD pixels, NaN: no stripe), and its peak grey level, same shape.
    windows : dict[str, tuple of (ndarray, ndarray)] or None
        ``{camera: (window, row0)}``: raw column windows around the stripe, uint8, shape
        ``(k1 - k0, cols, W)``, and the CCD row of each window's first pixel, int, shape
        ``(k1 - k0, cols)``; the inspector's own sub-pixel estimator finds the stripe in them.
    frames : dict[str, ndarray or list] or None
        ``{camera: frames}``: full CCD frames, uint8, shape ``(k1 - k0, H, W)``, or a list of
        ``k1 - k0`` frames with None for a dropped frame.

    Notes
    -----
    Read access by key (``block["xray"]``, ``block.get("profiles")``) is kept for the callers that
    handled blocks as dicts; :func:`as_tick_block` converts such a dict.
    """

    k0: int
    k1: int
    xray: np.ndarray | None = None
    profiles: dict[str, Any] | None = None
    windows: dict[str, Any] | None = None
    frames: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        try:
            k0, k1 = int(self.k0), int(self.k1)
        except (TypeError, ValueError):
            raise TypeError(f"k0 and k1 must be integer ticks, got {self.k0!r} and {self.k1!r}") from None
        if k1 < k0:
            raise ValueError(f"a tick block covers ticks [k0, k1) with k1 >= k0, got k0={k0}, k1={k1}")
        object.__setattr__(self, "k0", k0)
        object.__setattr__(self, "k1", k1)

    @property
    def n_ticks(self) -> int:
        """``k1 - k0``."""
        return self.k1 - self.k0

    def __getitem__(self, key: str) -> Any:
        if key not in _FIELDS:
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        """``block[key]`` if ``key`` is a field, else ``default`` (dict-style read access)."""
        return getattr(self, key) if key in _FIELDS else default

    @classmethod
    def from_mapping(cls, block: Mapping[str, Any]) -> TickBlock:
        """A block from a dict with keys ``k0``, ``k1`` and any of the other attributes (others ignored).

        Raises
        ------
        KeyError
            When ``k0`` or ``k1`` is missing.
        """
        missing = [k for k in ("k0", "k1") if k not in block]
        if missing:
            raise KeyError(f"a tick block needs 'k0' and 'k1' (tick range [k0, k1)); missing {missing}")
        return cls(**{k: block[k] for k in _FIELDS if k in block})


_FIELDS = tuple(f.name for f in fields(TickBlock))


def as_tick_block(block: TickBlock | Mapping[str, Any]) -> TickBlock:
    """``block`` itself if it is a :class:`TickBlock`, else :meth:`TickBlock.from_mapping` of it.

    Raises
    ------
    TypeError
        When ``block`` is neither a TickBlock nor a mapping.
    """
    if isinstance(block, TickBlock):
        return block
    if isinstance(block, Mapping):
        return TickBlock.from_mapping(block)
    raise TypeError(f"block must be a TickBlock or a dict with 'k0', 'k1', 'xray', ..., got {type(block).__name__}")
