"""The live page served from a child process: the line's process only pickles its events onto a pipe.

:class:`LivePage` has the interface of :class:`~foodvision.web.server.LiveServer` that the
run commands use (``observer``, ``url``, ``port``, ``start``, ``stop``, ``wait_finished``,
``clients``), but the server (Starlette + uvicorn), the :class:`~foodvision.web.observer.WebObserver`
and the page's state live in a child process (:class:`~foodvision.io.sidecar.ProcessObserver`,
``lossy=True``): reject pictures are dropped and counted when the child falls behind, the
final summary and every decision's latency always arrive, so the page's counters equal the
run's summary at the end.  ``walnut sort --serve`` and ``rig inspect --serve`` use it.
"""

from __future__ import annotations

import importlib.util
import logging
from typing import Any

from foodvision.io.observers import LineObserver
from foodvision.io.sidecar import ProcessObserver, dropped_before, event_time

__all__ = ["LivePage"]

logger = logging.getLogger(__name__)


def _check_web_available() -> None:
    """The 'web' extra's packages are installed (checked without importing them into the line's process)."""
    for mod in ("prometheus_client", "starlette", "uvicorn"):
        if importlib.util.find_spec(mod) is None:
            raise ImportError(f"the live web page needs the 'web' extra ({mod} is missing): "
                              "pip install 'foodvision[web]'")


class _Latency:
    """A walnut decision as the page sees it: only its latency (the child need not import the sorter)."""

    __slots__ = ("latency_ms",)

    def __init__(self, latency_ms: float) -> None:
        self.latency_ms = latency_ms


class _PageSender(ProcessObserver):
    """Line side of the page: a walnut block's decisions go as their latencies (ms), all the page reads of them."""

    def decisions(self, records) -> None:  # noqa: D102
        if records and not isinstance(records[0], dict):
            ms = [getattr(d, "latency_ms", None) for d in records]
            records = [float(m) for m in ms if m is not None and m == m]
            if not records:
                return
        super().decisions(records)


class _PageInChild(LineObserver):
    """Child side: a started :class:`~foodvision.web.server.LiveServer`, fed by its own observer."""

    def __init__(self, host: str, port: int, public: bool, token: str | None, assets: dict[str, Any] | None,
                 run_id: str | None, channel_size: int, pump_hz: float) -> None:
        from foodvision.web.server import LiveServer

        self.live = LiveServer(host, port, public=public, token=token, assets=assets, run_id=run_id,
                               channel_size=channel_size, pump_hz=pump_hz)
        self.obs = self.live.observer
        self.obs.clock = event_time            # the line's time of each event, not when it came through the pipe
        self._upstream = 0
        self.live.start()

    def _count_upstream(self) -> None:
        """Pictures the line's process dropped (pipe full) count as offered to and dropped by the channel."""
        n = dropped_before() - self._upstream
        if n > 0:
            self._upstream += n
            self.live.channel.offered += n
            self.live.channel.dropped += n

    def ready_info(self) -> dict[str, Any]:
        return {"port": self.live.port, "url": self.live.url}

    def run_start(self, meta: dict[str, Any]) -> None:  # noqa: D102
        self._count_upstream()
        self.obs.run_start(meta)

    def decisions(self, records) -> None:  # noqa: D102
        self._count_upstream()
        if records and isinstance(records[0], float):      # walnut: the latencies _PageSender sent
            records = [_Latency(ms) for ms in records]
        self.obs.decisions(records)

    def reject_image(self, event: dict[str, Any]) -> None:  # noqa: D102
        self._count_upstream()
        self.obs.reject_image(event)

    def status(self, state: dict[str, Any]) -> None:  # noqa: D102
        self._count_upstream()
        self.obs.status(state)

    def run_end(self, summary: dict[str, Any]) -> None:  # noqa: D102
        self._count_upstream()
        self.obs.run_end(summary)

    def wait_finished(self, timeout: float) -> bool:
        return self.live.wait_finished(timeout)

    def clients(self) -> int:
        return int(self.live.clients)

    def close(self) -> dict[str, Any]:
        self.live.stop()
        ch = self.live.channel
        return {"offered": ch.offered, "dropped": ch.dropped, "clients": int(self.live.clients)}


class LivePage:
    """The operator's page of one line, served by a child process.

    Parameters are those of :class:`~foodvision.web.server.LiveServer` (checked here, in the
    line's process, before the child starts).

    Parameters
    ----------
    host : str
    port : int
        0 picks a free one (read :attr:`port` after :meth:`start`).
    public : bool
    token : str, optional
    assets : dict, optional
    run_id : str, optional
    channel_size : int
    pump_hz : float
    preload : tuple of str
        Modules of event objects the child will unpickle, imported before it reports ready
        (walnut decisions go as their latencies: the child needs no sorter module).
    start_timeout_s : float
        Longest wait for the child to serve, s.

    Attributes
    ----------
    observer : foodvision.io.sidecar.ProcessObserver
        Pass it to ``simulate_sort`` / ``inspect_recording`` (``observers=[...]``); its
        ``dropped`` counts reject pictures the child had no room for.
    result : dict or None
        After :meth:`stop`: the child's ``offered`` / ``dropped`` events of its channel, ``clients``.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, public: bool = False, token: str | None = None,
                 assets: dict[str, Any] | None = None, run_id: str | None = None, channel_size: int = 64,
                 pump_hz: float = 2.0, preload: tuple[str, ...] = (), start_timeout_s: float = 60.0) -> None:
        from foodvision.web.server import check_server_args

        _check_web_available()
        token = check_server_args(host, port, public=public, token=token, pump_hz=pump_hz)
        if not isinstance(channel_size, int) or channel_size < 1:
            raise ValueError(f"channel_size must be an integer >= 1, got {channel_size!r}")
        self.host, self.port, self.token = host, int(port), token
        self.run_id = run_id
        self.result: dict[str, Any] | None = None
        self.observer = _PageSender(
            _PageInChild, (host, int(port), bool(public), token, assets, run_id, channel_size, float(pump_hz)),
            lossy=True, name="foodvision-web", start=False, start_timeout_s=start_timeout_s, close_timeout_s=15.0,
            preload=tuple(preload))

    @property
    def url(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    @property
    def pid(self) -> int | None:
        """The serving process's id."""
        return self.observer.pid

    def start(self) -> LivePage:
        """Start the child; returns once it accepts connections.

        Raises
        ------
        OSError
            The address cannot be bound (the child's error).
        foodvision.io.sidecar.SidecarError
            The child did not start.
        """
        self.observer.start()
        self.port = int(self.observer.info["port"])
        logger.info("live page on %s (served by process %d)", self.url.split("?")[0], self.observer.pid,
                    extra={"run_id": self.run_id})
        return self

    @property
    def clients(self) -> int:
        """Pages connected to the live stream now (0 once stopped)."""
        try:
            return int(self.observer.call("clients", timeout=10.0))
        except Exception:  # noqa: BLE001 - stopped or gone
            return 0

    def wait_finished(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s) until the page shows the end of the run; True if it does."""
        try:
            return bool(self.observer.call("wait_finished", float(timeout), timeout=float(timeout) + 10.0))
        except Exception as exc:  # noqa: BLE001 - a page that died never stops the run
            logger.warning("live page: %s", exc)
            return False

    def stop(self) -> dict[str, Any] | None:
        """Stop serving and end the child (bounded); returns :attr:`result`."""
        self.result = self.observer.close()
        logger.info("live page stopped", extra={"run_id": self.run_id})
        return self.result

    def __enter__(self) -> LivePage:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
