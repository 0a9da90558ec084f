"""The live server: Starlette served by uvicorn in a background thread of the line's process.

Binding rule (see ``docs/web.md``): the server binds ``127.0.0.1`` unless told
otherwise.  Only the names ``127.0.0.1``, ``::1`` and ``localhost`` count as *this
machine only*; any other address (``0.0.0.0``, a LAN address, and also the other
loopback addresses such as ``127.0.0.2``, which containers and port forwarders may
expose) is *another interface*: it must be asked for explicitly (``public=True``,
``--serve-public``) and needs an access token.  When a token is set, every request
must present it (``Authorization: Bearer TOKEN``, ``?token=TOKEN`` once, which sets a
cookie, or that cookie); without it the answer is 401.  The server is read-only: it
has no control endpoint, and every method but GET and HEAD is refused.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

from foodvision.web.channel import LossyChannel
from foodvision.web.observer import WebObserver

__all__ = ["LiveServer", "parse_bind", "check_bind", "check_server_args", "LOCAL_HOSTS", "TOKEN_ENV", "describe_asset"]

logger = logging.getLogger(__name__)

#: bind names that mean "this machine only" (no token needed)
LOCAL_HOSTS = ("127.0.0.1", "::1", "localhost")
#: environment variable read for the access token when none is given
TOKEN_ENV = "FOODVISION_WEB_TOKEN"


def _require_web() -> None:
    try:
        import prometheus_client  # noqa: F401
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"the live web page needs the 'web' extra ({exc.name} is missing): "
                          "pip install 'foodvision[web]'") from None


def parse_bind(text: str) -> tuple[str, int]:
    """Split ``HOST:PORT`` (``[::1]:PORT`` for IPv6; ``PORT`` alone means 127.0.0.1).

    Parameters
    ----------
    text : str

    Returns
    -------
    host : str
    port : int
        0 picks a free port.
    """
    s = str(text).strip()
    if s.isdigit():
        host, port = "127.0.0.1", s
    elif s.startswith("["):
        host, _, port = s[1:].partition("]:")
    else:
        host, _, port = s.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"--serve expects HOST:PORT (e.g. 127.0.0.1:8080, port 0 = any free port), got {text!r}")
    return host, int(port)


def check_bind(host: str, *, public: bool = False, token: str | None = None) -> bool:
    """Apply the binding rule; returns True if ``host`` is another interface than this machine's loopback.

    Raises
    ------
    ValueError
        ``host`` is not one of :data:`LOCAL_HOSTS` and ``public`` is False, or no token is given.
    """
    other = host not in LOCAL_HOSTS
    if other and not public:
        raise ValueError(f"serving on {host!r} exposes the page beyond this machine: pass --serve-public "
                         f"(and an access token) to do so, or bind 127.0.0.1")
    if other and not token:
        raise ValueError(f"serving on {host!r} needs an access token: pass --serve-token TOKEN or set {TOKEN_ENV}")
    return other


def _sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def describe_asset(path: str | os.PathLike | None, *, kind: str, sha256: str | None = None,
                   report: str | os.PathLike | None = None, name: str | None = None) -> dict[str, Any]:
    """Name, hash, date and report of a file the line uses (a model, a calibration).

    Parameters
    ----------
    path : path-like or None
        The file (None: only ``name`` / ``sha256`` are known).
    kind : str
        ``"model"`` or ``"calibration"`` (the report is served under ``/reports/KIND/``).
    sha256 : str, optional
        The identity to show (default: the file's SHA-256).
    report : path-like, optional
        An HTML report file; its folder is served read-only.
    """
    out: dict[str, Any] = {"kind": kind, "name": name}
    if path is not None:
        p = Path(path)
        out["name"] = name or p.name
        out["path"] = str(p)
        if p.is_file():
            out["date"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(p.stat().st_mtime))
            out["sha256"] = sha256 or _sha256(p)
    if sha256:
        out["sha256"] = sha256
    if report is not None and Path(report).is_file():
        r = Path(report)
        out["report_dir"] = str(r.parent)
        out["report"] = f"reports/{kind}/{r.name}"
    return out


def check_server_args(host: str, port: int, *, public: bool = False, token: str | None = None,
                      pump_hz: float = 2.0) -> str | None:
    """Check the arguments of a live server against the binding rule; return the token to use.

    The token is ``token``, else ``$FOODVISION_WEB_TOKEN`` when ``host`` is not this machine's
    loopback.  Raises ValueError (the binding rule, a port outside 0..65535, ``pump_hz <= 0``).
    """
    if token is None and host not in LOCAL_HOSTS:
        token = os.environ.get(TOKEN_ENV) or None
    check_bind(host, public=public, token=token)
    if not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"port must be an integer in 0..65535, got {port!r}")
    if not pump_hz > 0:
        raise ValueError(f"pump_hz must be > 0, got {pump_hz!r}")
    return token


def _quiet_server(uvicorn):
    """uvicorn's server class, its housekeeping loop waking once a second instead of ten times.

    The server shares the interpreter with the line: each wake-up of its thread takes the GIL
    from the line's thread, so the server wakes only when there is work (a new frame, a
    request) and once a second to check for shutdown.
    """
    import asyncio

    class QuietServer(uvicorn.Server):
        async def main_loop(self) -> None:
            while not await self.on_tick(0):        # tick 0: uvicorn refreshes its Date header
                await asyncio.sleep(1.0)

    return QuietServer


class LiveServer:
    """The operator's page of one line, served from a background thread.

    Parameters
    ----------
    host : str
        Interface to bind (see the module docstring for the rule).
    port : int
        Port; 0 picks a free one (read :attr:`port` after :meth:`start`).
    public : bool
        Allow an interface other than this machine's loopback (needs ``token``).
    token : str, optional
        Access token; default ``$FOODVISION_WEB_TOKEN`` when binding another interface.
    assets : dict, optional
        ``{"model": describe_asset(...), "calibration": describe_asset(...)}``.
    run_id : str, optional
        Run id for the page and the logs.
    channel_size : int
        Capacity of the lossy event channel.
    pump_hz : float
        How often the server reads the channel (and the page may change), Hz.

    Attributes
    ----------
    observer : WebObserver
        Pass it to ``simulate_sort`` / ``inspect_recording`` (``observers=[...]``).
    url : str
        The page's address (with ``?token=`` when a token is set).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, public: bool = False, token: str | None = None,
                 assets: dict[str, Any] | None = None, run_id: str | None = None, channel_size: int = 64,
                 pump_hz: float = 2.0) -> None:
        _require_web()
        token = check_server_args(host, port, public=public, token=token, pump_hz=pump_hz)
        from foodvision.web.state import LiveState

        self.host, self.port, self.token = host, int(port), token
        self.channel = LossyChannel(int(channel_size))
        self.observer = WebObserver(self.channel, run_id=run_id)
        self.state = LiveState(self.channel, assets=assets)
        self.pump_interval = 1.0 / float(pump_hz)
        self.closing = False
        self.clients = 0
        self._server = None
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def url(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    def start(self, timeout: float = 15.0) -> LiveServer:
        """Bind and serve in a daemon thread; returns once the server accepts connections."""
        import uvicorn

        from foodvision.web.app import build_app

        fam = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(fam, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise OSError(f"cannot serve on {self.host}:{self.port}: {exc.strerror}; choose another --serve "
                          "HOST:PORT (port 0 picks a free one)") from None
        sock.listen(64)
        self.port = sock.getsockname()[1]
        config = uvicorn.Config(build_app(self), log_config=None, access_log=False, lifespan="on",
                                http="h11", ws="none",
                                timeout_graceful_shutdown=2, log_level="warning")
        self._server = _quiet_server(uvicorn)(config)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]},
                                        name="foodvision-web", daemon=True)
        self._thread.start()
        t_end = time.monotonic() + float(timeout)
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > t_end:
                raise RuntimeError(f"the web server did not start on {self.host}:{self.port}")
            time.sleep(0.02)
        self._sock = sock
        logger.info("live page on %s (%s)", self.url.split("?")[0], "token required" if self.token else "no token",
                    extra={"run_id": self.observer.run_id})
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop serving (closes the live streams) and wait for the thread (at most ``timeout`` s)."""
        self.closing = True
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                self._server.force_exit = True
                self._thread.join(timeout)
        try:
            self._sock.close()
        except Exception:  # noqa: BLE001
            pass
        logger.info("live page stopped", extra={"run_id": self.observer.run_id})

    def __enter__(self) -> LiveServer:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def wait_finished(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s) until the page shows the end of the run; True if it does."""
        t_end = time.monotonic() + float(timeout)
        while time.monotonic() < t_end:
            if self.state.summary is not None:
                return True
            time.sleep(0.05)
        return self.state.summary is not None
