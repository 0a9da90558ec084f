"""The ``--scheduler ADDRESS`` / ``--dask N`` options shared by the batch commands."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any

import click

__all__ = ["cluster_options", "client_from_options"]


def cluster_options(fn: Callable) -> Callable:
    """Add ``--scheduler ADDRESS`` and ``--dask N`` to a click command."""
    fn = click.option("--dask", "dask_workers", type=click.IntRange(min=1), default=None,
                      help="Run on a local Dask cluster of N worker processes (started and stopped here).")(fn)
    fn = click.option("--scheduler", "scheduler", type=str, default=None, metavar="ADDRESS",
                      help="Run on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:8786); workers "
                           "must see the same paths.")(fn)
    return fn


@contextlib.contextmanager
def client_from_options(scheduler: str | None, dask_workers: int | None, *, quiet: bool = False) -> Iterator[Any]:
    """The client for the options (``None``: run locally), with errors as click errors."""
    from foodvision.cluster.client import ClusterError, open_client

    if scheduler is not None and dask_workers is not None:
        raise click.UsageError("give either --scheduler ADDRESS or --dask N, not both")

    def say(msg: str) -> None:
        if not quiet:
            click.echo(msg, err=True)

    try:
        with open_client(scheduler, dask_workers, say=say) as client:
            yield client
    except ClusterError as exc:
        raise click.ClickException(str(exc)) from None
