"""Line actions sent to the PLC: air jets, product rejects and the line status.

Every action carries encoder counts, never wall time: the PLC executes it when
its own encoder count reaches :attr:`action_count`.  Every action has an
idempotent ``action_id`` (unsigned 63-bit), fixed when the action is made and
reused on every re-send, so that a PLC that has seen an id once ignores it the
second time (a command is never executed twice after a reconnection).

The same three types travel over both transports; :func:`encode` and
:func:`decode` give their fixed-size integer form (the Modbus command frame
and the OPC UA method arguments, ``docs/plc.md``).

Kinds
-----
``AirJet`` (kind 1)
    Open nozzles ``nozzle0..nozzle1`` (inclusive) at encoder count
    ``open_count`` and close them at ``close_count``.
``ProductReject`` (kind 2)
    Reject product ``product_id`` with the reject gate over encoder ticks
    ``tick0..tick1`` (counts at the gate), for ``reason``.
``LineStatus`` (kind 3)
    The vision side's state (``running``, ``fail_safe``, ``stopped``) and why.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["ARMED", "DUPLICATE", "LATE", "INVALID", "STATUS_NAMES", "AirJet", "ProductReject", "LineStatus", "Action",
           "encode", "decode", "FRAME_WORDS", "REASONS", "STATES", "reason_code", "reason_name"]

#: 32-bit words of one encoded action (see :func:`encode`)
FRAME_WORDS = 8

#: reason codes of the wire format (a reason not listed travels as 0 = "other")
REASONS = ("other", "shell", "late", "region", "classifier_error", "out_of_distribution", "oversize", "truncated",
           "too_small", "cluster", "bone", "metal", "glass", "stone", "plastic", "contaminant", "fail_safe", "lost")
#: line states of the wire format
STATES = ("running", "fail_safe", "stopped", "product_stopped")

_U31 = (1 << 31) - 1


def reason_code(reason: str) -> int:
    """Wire code of a reason (its first word before ``:`` or `` (``; 0 if not in :data:`REASONS`)."""
    key = str(reason).split(":")[0].split(" (")[0].strip()
    return REASONS.index(key) if key in REASONS else 0


def reason_name(code: int) -> str:
    """Reason of a wire code (``"other"`` for an unknown code)."""
    return REASONS[code] if 0 <= int(code) < len(REASONS) else "other"


def _check_id(action_id: Any) -> int:
    if not isinstance(action_id, int) or isinstance(action_id, bool) or not 0 < action_id < (1 << 63):
        raise ValueError(f"action_id must be an int in [1, 2**63), got {action_id!r}; take ids from "
                         "foodvision.plc.link.PlcLink.new_id() so that re-sends reuse them")
    return action_id


def _check_count(v: Any, name: str) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= 0xFFFFFFFF:
        raise ValueError(f"{name} must be an encoder count (int in [0, 2**32)), got {v!r}")
    return v


@dataclass(frozen=True)
class AirJet:
    """Open a range of air nozzles between two encoder counts.

    Parameters
    ----------
    action_id : int
        Idempotent id (the PLC executes an id once).
    nozzle0, nozzle1 : int
        First and last nozzle, inclusive (0-based).
    open_count, close_count : int
        Encoder counts at which the valves are commanded open and closed.
    fragment_id : int
        Sorter object id (-1 for a region).
    reason : str
    """

    action_id: int
    nozzle0: int
    nozzle1: int
    open_count: int
    close_count: int
    fragment_id: int = -1
    reason: str = "shell"

    def __post_init__(self) -> None:
        _check_id(self.action_id)
        _check_count(self.open_count, "AirJet.open_count")
        _check_count(self.close_count, "AirJet.close_count")
        if not 0 <= self.nozzle0 <= self.nozzle1 <= 0xFFFF:
            raise ValueError(f"AirJet nozzles must satisfy 0 <= nozzle0 <= nozzle1 <= 65535, got "
                             f"{self.nozzle0}..{self.nozzle1}")
        if self.close_count < self.open_count:
            raise ValueError(f"AirJet.close_count ({self.close_count}) must be >= open_count ({self.open_count})")

    kind = 1

    @property
    def action_count(self) -> int:
        """Encoder count at which the PLC must act."""
        return self.open_count

    @property
    def end_count(self) -> int:
        """Encoder count at which the action ends."""
        return self.close_count

    def to_dict(self) -> dict[str, Any]:
        return {"type": "air_jet", **asdict(self)}


@dataclass(frozen=True)
class ProductReject:
    """Reject one product with the reject gate over a range of encoder ticks.

    Parameters
    ----------
    action_id : int
    product_id : int
        Product index of the inspection.
    tick0, tick1 : int
        Encoder counts over which the gate is open (the product's ticks at the gate).
    reason : str
        What was found (``bone``, ``metal``, ...; several joined with ``+``: the first travels).
    """

    action_id: int
    product_id: int
    tick0: int
    tick1: int
    reason: str = "contaminant"

    kind = 2

    def __post_init__(self) -> None:
        _check_id(self.action_id)
        _check_count(self.tick0, "ProductReject.tick0")
        _check_count(self.tick1, "ProductReject.tick1")
        if self.tick1 < self.tick0:
            raise ValueError(f"ProductReject.tick1 ({self.tick1}) must be >= tick0 ({self.tick0})")
        if not 0 <= self.product_id <= 0xFFFFFFFF:
            raise ValueError(f"ProductReject.product_id must be in [0, 2**32), got {self.product_id!r}")

    @property
    def action_count(self) -> int:
        return self.tick0

    @property
    def end_count(self) -> int:
        return self.tick1

    def to_dict(self) -> dict[str, Any]:
        return {"type": "product_reject", **asdict(self)}


@dataclass(frozen=True)
class LineStatus:
    """The vision side's line state, sent to the PLC (and to SCADA).

    Parameters
    ----------
    action_id : int
    state : str
        One of :data:`STATES`.
    reason : str
        Why (e.g. ``lost``: the PLC link is down and the line runs fail-safe).
    count : int
        Encoder count the status refers to.
    """

    action_id: int
    state: str
    reason: str = ""
    count: int = 0

    kind = 3

    def __post_init__(self) -> None:
        _check_id(self.action_id)
        if self.state not in STATES:
            raise ValueError(f"LineStatus.state must be one of {STATES}, got {self.state!r}")
        _check_count(self.count, "LineStatus.count")

    @property
    def action_count(self) -> int:
        return self.count

    @property
    def end_count(self) -> int:
        return self.count

    def to_dict(self) -> dict[str, Any]:
        return {"type": "line_status", **asdict(self)}


Action = AirJet | ProductReject | LineStatus


def encode(action: Action) -> list[int]:
    """The action as :data:`FRAME_WORDS` unsigned 32-bit words.

    Layout: ``[id_hi, id_lo, kind, a, b, c, d, e]`` with, by kind,
    air jet ``a=nozzle0, b=nozzle1, c=open_count, d=close_count, e=reason``;
    product reject ``a=product_id, b=0, c=tick0, d=tick1, e=reason``;
    line status ``a=state, b=0, c=count, d=count, e=reason``.
    """
    hi, lo = action.action_id >> 32, action.action_id & 0xFFFFFFFF
    if isinstance(action, AirJet):
        body = [action.nozzle0, action.nozzle1, action.open_count, action.close_count, reason_code(action.reason)]
    elif isinstance(action, ProductReject):
        body = [action.product_id, 0, action.tick0, action.tick1, reason_code(action.reason)]
    elif isinstance(action, LineStatus):
        body = [STATES.index(action.state), 0, action.count, action.count, reason_code(action.reason)]
    else:
        raise TypeError(f"action must be an AirJet, ProductReject or LineStatus, got {type(action).__name__}")
    return [hi, lo, action.kind, *body]


def decode(words: list[int]) -> Action:
    """Inverse of :func:`encode` (reasons come back as their wire names)."""
    if len(words) != FRAME_WORDS:
        raise ValueError(f"an action frame has {FRAME_WORDS} words, got {len(words)}")
    hi, lo, kind, a, b, c, d, e = (int(w) for w in words)
    aid = (hi << 32) | lo
    if kind == 1:
        return AirJet(aid, a, b, c, d, -1, reason_name(e))
    if kind == 2:
        return ProductReject(aid, a, c, d, reason_name(e))
    if kind == 3:
        return LineStatus(aid, STATES[a] if 0 <= a < len(STATES) else "stopped", reason_name(e), c)
    raise ValueError(f"unknown action kind {kind} (expected 1 air jet, 2 product reject, 3 line status)")


#: Acknowledgement codes of the PLC for a received action (the wire protocol's answer).
ARMED, DUPLICATE, LATE, INVALID = 1, 2, 3, 4
STATUS_NAMES = {ARMED: "armed", DUPLICATE: "duplicate", LATE: "late", INVALID: "invalid"}
