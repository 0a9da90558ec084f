"""The operator's view: a live web page, Prometheus metrics and logs of a running line.

A :class:`~foodvision.web.observer.WebObserver` is a line observer
(:mod:`foodvision.io.observers`): on the line's thread it only counts and hands
snapshots to a bounded, lossy :class:`~foodvision.web.channel.LossyChannel`; a
:class:`~foodvision.web.server.LiveServer` (Starlette served by uvicorn in a
background thread) reads the channel, encodes the images, and pushes the page's
state to every connected browser over Server-Sent Events.  ``/metrics`` exposes the
same figures to Prometheus.  A :class:`~foodvision.web.process.LivePage` (what
``--serve`` runs) does all of it in a child process, fed through a pipe by
:class:`~foodvision.io.sidecar.ProcessObserver`.  See ``docs/web.md``.

The server needs the ``web`` extra (``pip install 'foodvision[web]'``); this package
imports it only when a server is built.
"""

import logging

from foodvision.web.channel import LossyChannel
from foodvision.web.observer import WebObserver

__all__ = ["LossyChannel", "WebObserver", "LiveServer", "LivePage", "parse_bind", "check_bind"]

# a library logs, the application decides where to (no stderr fallback for unconfigured logging)
logging.getLogger(__name__).addHandler(logging.NullHandler())


def __getattr__(name: str):
    if name in ("LiveServer", "parse_bind", "check_bind"):
        from foodvision.web import server

        return getattr(server, name)
    if name == "LivePage":
        from foodvision.web.process import LivePage

        return LivePage
    raise AttributeError(f"module 'foodvision.web' has no attribute {name!r}")
