"""Observers of a running line: the one way results leave a pipeline for other consumers.

A pipeline (the walnut sorter, the poultry inspector) calls its observers at fixed points
of a run; an observer forwards what it sees elsewhere (a PLC, a results database, an
operator's web page, metrics).  Observers never slow or stop the line:

* :class:`ObserverSet` calls each observer in turn and catches anything it raises: the
  exception is logged (``foodvision.io.observers`` logger) and counted in ``errors``; the
  observer is not called again after ``max_errors`` failures;
* an observer that needs to do slow work (network, disk) hands it to its own thread
  through a bounded queue and returns at once.

Events, in order, with the keyword arguments they receive:

``run_start(meta)``
    once, before the first block; ``meta`` is a JSON-able dict: ``line`` (``"walnut"`` or
    ``"poultry"``), ``run_id``, ``model_sha256`` / ``rig_sha256`` where known, ``config``.
``decisions(records)``
    the decisions of one block: walnut, one :class:`~foodvision.sorter.pipeline.Decision`
    per object; poultry, one ``ProductResult.to_dict()`` dict per finished product.
``commands(commands)``
    line actions decided in one block (walnut :class:`~foodvision.sorter.ejector.FireCommand`
    objects; poultry product-reject dicts), before they are due.
``reject_image(event)``
    a rejected object's picture, for live views: a JSON-able dict (``line``, an ``id``, the
    decision's figures) plus image arrays (walnut: ``image``, the fragment's grey crop,
    uint8 (h, w)); poultry products are not sent here: their crops are files in
    ``meta["crops_dir"]`` named by the product's ``crop``.  The arrays are the
    observer's to keep: the pipeline does not reuse them.  Encode them off the line's
    thread.
``status(state)``
    the running state after a block: a JSON-able dict of counters using the keys of the
    run's ``--json`` summary, plus ``state`` (``"running"``) and the belt position.
``run_end(summary)``
    once, with the run's final ``--json`` summary.

Events added later are optional: an observer without the method (not derived from
:class:`LineObserver`) is simply not told.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = ["LineObserver", "ObserverSet"]

logger = logging.getLogger(__name__)

_EVENTS = ("run_start", "decisions", "commands", "reject_image", "status", "run_end")


class LineObserver:
    """Base class of line observers: every event is a no-op; override the ones you need."""

    def run_start(self, meta: dict[str, Any]) -> None:  # noqa: D102
        pass

    def decisions(self, records: Sequence[dict[str, Any]]) -> None:  # noqa: D102
        pass

    def commands(self, commands: Sequence[Any]) -> None:  # noqa: D102
        pass

    def reject_image(self, event: dict[str, Any]) -> None:  # noqa: D102
        pass

    def status(self, state: dict[str, Any]) -> None:  # noqa: D102
        pass

    def run_end(self, summary: dict[str, Any]) -> None:  # noqa: D102
        pass


class ObserverSet:
    """Fan one event out to several observers; a failing observer never stops the line.

    Parameters
    ----------
    observers : iterable of LineObserver, optional
    max_errors : int
        An observer that raised this many times is dropped for the rest of the run
        (logged once).
    """

    def __init__(self, observers: Iterable[LineObserver] | None = None, *, max_errors: int = 10) -> None:
        self.observers = [o for o in (observers or ()) if o is not None]
        if int(max_errors) < 1:
            raise ValueError(f"max_errors must be >= 1, got {max_errors!r}")
        self.max_errors = int(max_errors)
        self.errors: dict[str, int] = {}

    def __bool__(self) -> bool:
        return bool(self.observers)

    def __len__(self) -> int:
        return len(self.observers)

    def _emit(self, event: str, arg: Any) -> None:
        for obs in list(self.observers):
            name = type(obs).__name__
            fn = getattr(obs, event, None)
            if fn is None:          # an optional event the observer does not implement
                continue
            try:
                fn(arg)
            except Exception:  # an observer must never stop the line
                n = self.errors[name] = self.errors.get(name, 0) + 1
                logger.exception("observer %s failed on %s (%d of %d allowed)", name, event, n, self.max_errors)
                if n >= self.max_errors:
                    logger.error("observer %s dropped after %d failures", name, n)
                    self.observers.remove(obs)

    def run_start(self, meta: dict[str, Any]) -> None:
        """Send ``run_start`` to every observer."""
        self._emit("run_start", meta)

    def decisions(self, records: Sequence[dict[str, Any]]) -> None:
        """Send one block's decision records to every observer."""
        if records:
            self._emit("decisions", records)

    def commands(self, commands: Sequence[Any]) -> None:
        """Send one block's line actions to every observer."""
        if commands:
            self._emit("commands", commands)

    def reject_image(self, event: dict[str, Any]) -> None:
        """Send one rejected object's picture to every observer."""
        self._emit("reject_image", event)

    def status(self, state: dict[str, Any]) -> None:
        """Send the running state to every observer."""
        self._emit("status", state)

    def run_end(self, summary: dict[str, Any]) -> None:
        """Send the final summary to every observer."""
        self._emit("run_end", summary)
