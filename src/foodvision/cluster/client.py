"""Connecting to a Dask scheduler, or starting a local cluster of worker processes."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["ClusterError", "open_client"]

logger = logging.getLogger(__name__)


class ClusterError(RuntimeError):
    """The cluster could not be reached or started."""


def _require_distributed():
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - the extra is part of the test install
        raise ClusterError("running on a Dask cluster needs the 'cluster' extra: "
                           "pip install 'foodvision[cluster]'") from exc
    return distributed


@contextlib.contextmanager
def open_client(scheduler: str | None = None, n_workers: int | None = None, *, threads_per_worker: int = 1,
                timeout_s: float = 30.0, memory_limit: str | None = "auto",
                say: Callable[[str], None] | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` for ``scheduler``, or for a new local cluster of ``n_workers``.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:8786``), e.g. one started with
        ``dask-scheduler`` and joined by ``dask-worker`` processes.
    n_workers : int, optional
        Start a ``distributed.LocalCluster`` of this many worker *processes* on
        127.0.0.1 instead (``threads_per_worker`` threads each), closed on exit.
    threads_per_worker : int
        Threads per local worker (default 1: one task per process, so that numeric
        libraries do not oversubscribe the cores).
    timeout_s : float
        How long to wait for the scheduler, s.
    memory_limit : str, optional
        Per-worker memory limit of a local cluster (``distributed``'s syntax).
    say : callable(str), optional
        Told the dashboard address (the CLI prints it).

    Yields
    ------
    distributed.Client or None
        ``None`` when neither ``scheduler`` nor ``n_workers`` is given: the caller
        runs locally.

    Raises
    ------
    ValueError
        Both or invalid options.
    ClusterError
        The scheduler cannot be reached.
    """
    if scheduler is not None and n_workers is not None:
        raise ValueError(f"give either scheduler ({scheduler!r}) or n_workers ({n_workers!r}), not both")
    if scheduler is None and n_workers is None:
        yield None
        return
    if n_workers is not None and (int(n_workers) != n_workers or n_workers < 1):
        raise ValueError(f"n_workers must be a positive integer, got {n_workers!r}")
    if int(threads_per_worker) != threads_per_worker or threads_per_worker < 1:
        raise ValueError(f"threads_per_worker must be a positive integer, got {threads_per_worker!r}")
    distributed = _require_distributed()
    cluster = None
    try:
        if scheduler is not None:
            if not isinstance(scheduler, str) or not scheduler.strip():
                raise ValueError(f"scheduler must be an address such as 'tcp://127.0.0.1:8786', got {scheduler!r}")
            try:
                client = distributed.Client(scheduler, timeout=f"{float(timeout_s)}s")
            except (OSError, TimeoutError) as exc:
                raise ClusterError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}; start one with "
                                   "'dask-scheduler' (and workers with 'dask-worker ADDRESS') or use --dask N "
                                   "for a local cluster") from exc
        else:
            cluster = distributed.LocalCluster(n_workers=int(n_workers), threads_per_worker=int(threads_per_worker),
                                               processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                               memory_limit=memory_limit, silence_logs=logging.WARNING)
            client = distributed.Client(cluster)
        link = getattr(client, "dashboard_link", None)
        logger.info("dask client on %s (dashboard %s)", client.scheduler.address if client.scheduler else scheduler,
                    link)
        if say is not None:
            say(f"Dask dashboard: {link}")
        try:
            yield client
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
