"""Mapping a function over items on a Dask cluster, results in input order."""

from __future__ import annotations

import logging
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from foodvision._progress import Progress, report

__all__ = ["TaskFailure", "map_ordered"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TaskFailure:
    """A task that failed on its input: which input, and why.

    Attributes
    ----------
    index : int
        Position of the item in the input sequence.
    item : str
        ``repr`` of the item (a path, a seed...), for messages.
    error : str
        ``"ExceptionType: message"`` as raised on the worker.
    """

    index: int
    item: str
    error: str

    def __str__(self) -> str:
        return f"item {self.index} ({self.item}): {self.error}"


def map_ordered(client: Any, fn: Callable[..., Any], items: Sequence[Any], *, shared: Sequence[Any] = (),
                progress: Progress | None = None, errors: str = "raise", retries: int = 0,
                key: str | None = None) -> list[Any]:
    """``[fn(item, *shared) for item in items]`` as one Dask task per item.

    Parameters
    ----------
    client : distributed.Client
    fn : callable
        A module-level function (it is pickled to the workers).
    items : sequence
        Small task inputs (paths, seeds, indices): never large data.
    shared : sequence
        Arguments common to every task (a feature matrix, a calibration, a model):
        scattered once to every worker (``broadcast=True``), not once per task.
    progress : callable(done, total), optional
    errors : {"raise", "collect"}
        ``"raise"``: the first failed task raises ``RuntimeError`` naming its item,
        after the other tasks were cancelled.  ``"collect"``: a failed task's result
        is a :class:`TaskFailure` and the others finish.
    retries : int
        Extra attempts of a task that *raised* (a task lost with a killed worker is
        always resubmitted by the scheduler, up to ``distributed.scheduler.allowed-failures``).
    key : str, optional
        Prefix of the task keys (shown on the dashboard).

    Returns
    -------
    list
        One result per item, in input order.
    """
    if errors not in ("raise", "collect"):
        raise ValueError(f"errors must be 'raise' or 'collect', got {errors!r}")
    if int(retries) != retries or retries < 0:
        raise ValueError(f"retries must be a non-negative integer, got {retries!r}")
    from distributed import as_completed

    items = list(items)
    n = len(items)
    report(progress, 0, n)
    if n == 0:
        return []
    # hash=False and a fresh run id: a second map over the same shared data never depends on the
    # keys of an earlier one, which the scheduler may already have released
    shared_f = [client.scatter(s, broadcast=True, hash=False) for s in shared]
    run = uuid.uuid4().hex[:12]
    prefix = key or getattr(fn, "__name__", "task")
    futures = [client.submit(fn, item, *shared_f, key=f"{prefix}-{run}-{i}", retries=int(retries), pure=False)
               for i, item in enumerate(items)]
    index = {f.key: i for i, f in enumerate(futures)}
    out: list[Any] = [None] * n
    done = 0
    try:
        for fut in as_completed(futures):
            i = index[fut.key]
            if fut.status == "error":
                exc = fut.exception()
                failure = TaskFailure(i, repr(items[i]), f"{type(exc).__name__}: {exc}")
                logger.warning("task failed: %s", failure)
                if errors == "raise":
                    raise RuntimeError(f"task failed on {failure}")
                out[i] = failure
            else:
                out[i] = fut.result()
            done += 1
            report(progress, done, n)
    finally:
        client.cancel([f for f in futures if not f.done()])
    return out
