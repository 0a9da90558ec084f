"""The reason key of a decision: the reason without its details, the unit of the counts by reason."""

from __future__ import annotations

import re

_N_DETECTIONS = re.compile(r"^\d+ detection\(s\)$")


def reason_key(reason: str | None) -> str:
    """Short key of a decision reason.

    ``"dark: 12 px saturated"`` -> ``"dark"``, ``"late (meat)"`` -> ``"late"``, the poultry
    line's ``"3 detection(s); incomplete: ..."`` -> ``"detections"`` (its first reason), an
    empty reason -> ``"clean"``.  The walnut sorter counts its ``reject_reasons`` with the
    same rule.
    """
    if not reason:
        return "clean"
    first = str(reason).split("; ")[0]
    key = first.split(":")[0].split(" (")[0].strip()
    if _N_DETECTIONS.match(key):
        return "detections"
    return key[:64] or "clean"
