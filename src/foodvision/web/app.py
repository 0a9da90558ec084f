"""The Starlette application of the live page: routes, access token, Server-Sent Events.

Routes (all GET/HEAD; every other method is refused: the page is read-only)::

    /              the page (package data: HTML, JS, CSS; nothing from a CDN)
    /static/...    its script and style sheet
    /events        Server-Sent Events: one ``frame`` event per change (the page may skip frames)
    /state.json    the current frame
    /metrics       Prometheus text exposition (a registry of this server)
    /img/KEY.png   pictures of the last rejects
    /strip.png     the poultry line's compensated X-ray strip
    /reports/KIND/ the model's or the calibration's report, when known
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import logging
from pathlib import Path
from typing import Any

__all__ = ["build_app", "STATIC"]

logger = logging.getLogger(__name__)

STATIC = Path(__file__).with_name("static")
_COOKIE = "foodvision_token"
_HEARTBEAT_S = 10.0


def _cookie(headers: list[tuple[bytes, bytes]]) -> str | None:
    for k, v in headers:
        if k == b"cookie":
            for part in v.decode("latin-1").split(";"):
                name, _, val = part.strip().partition("=")
                if name == _COOKIE:
                    return val
    return None


class TokenGate:
    """ASGI middleware: every HTTP request must present the token (when one is set) and be GET or HEAD."""

    def __init__(self, app: Any, live: Any) -> None:
        self.app, self.live = app, live

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        from starlette.datastructures import QueryParams
        from starlette.responses import PlainTextResponse

        method = scope.get("method", "GET")
        run_id = self.live.observer.run_id or self.live.state.run_id
        client = (scope.get("client") or ("?",))[0]
        tok = self.live.token
        via_query = False
        if tok:
            given = None
            for k, v in scope.get("headers", []):
                if k == b"authorization" and v.lower().startswith(b"bearer "):
                    given = v[7:].decode("latin-1").strip()
            if given is None:
                q = QueryParams(scope.get("query_string", b"").decode("latin-1")).get("token")
                if q is not None:
                    given, via_query = q, True
            if given is None:
                given = _cookie(scope.get("headers", []))
            if given is None or not hmac.compare_digest(given.encode(), tok.encode()):
                logger.warning("refused %s %s from %s: %s access token", method, scope.get("path"), client,
                               "no" if given is None else "wrong", extra={"run_id": run_id})
                return await PlainTextResponse("access token required (Authorization: Bearer TOKEN or ?token=TOKEN)",
                                               status_code=401)(scope, receive, send)
        if method not in ("GET", "HEAD"):
            logger.warning("refused %s %s from %s: the page is read-only", method, scope.get("path"), client,
                           extra={"run_id": run_id})
            return await PlainTextResponse("read-only: this server accepts no commands", status_code=405,
                                           headers={"Allow": "GET, HEAD"})(scope, receive, send)
        if via_query:
            async def send_with_cookie(msg):
                if msg["type"] == "http.response.start":
                    msg = dict(msg)
                    msg["headers"] = list(msg.get("headers", [])) + [
                        (b"set-cookie", f"{_COOKIE}={tok}; HttpOnly; SameSite=Strict; Path=/".encode())]
                await send(msg)
            return await self.app(scope, receive, send_with_cookie)
        return await self.app(scope, receive, send)


def build_app(live: Any):
    """The Starlette app of a :class:`~foodvision.web.server.LiveServer`."""
    from starlette.applications import Starlette
    from starlette.middleware import Middleware
    from starlette.responses import FileResponse, Response, StreamingResponse
    from starlette.routing import Mount, Route
    from starlette.staticfiles import StaticFiles

    from foodvision.web.metrics import make_registry, render

    state = live.state
    registry = make_registry(state, lambda: live.clients)
    cache: dict[str, Any] = {"version": -1, "text": ""}
    changed = asyncio.Event

    def frame_text() -> str:
        if cache["version"] != state.version:
            cache["text"] = json.dumps(state.frame(), default=str, allow_nan=False)
            cache["version"] = state.version
        return cache["text"]

    async def pump_forever(ev: asyncio.Event) -> None:
        while not live.closing:
            try:
                if state.pump():
                    ev.set()
            except Exception:
                logger.exception("live view: error reading the line's channel", extra={"run_id": state.run_id})
            await asyncio.sleep(live.pump_interval)
        ev.set()                # the streams see the server closing

    @contextlib.asynccontextmanager
    async def lifespan(app):
        # imported before the line starts, not during it
        import PIL.PngImagePlugin  # noqa: F401
        import prometheus_client.exposition  # noqa: F401

        app.state.changed = changed()
        task = asyncio.create_task(pump_forever(app.state.changed))
        try:
            yield
        finally:
            live.closing = True
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def index(request):
        return FileResponse(STATIC / "index.html", media_type="text/html")

    async def state_json(request):
        return Response(frame_text(), media_type="application/json")

    async def metrics(request):
        body, ctype = render(registry)
        return Response(body, media_type=ctype)

    async def image(request):
        png = state.image_png(request.path_params["key"])
        if png is None:
            return Response(status_code=404)
        return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=3600"})

    async def strip(request):
        png = state.strip_png()
        if png is None:
            return Response(status_code=404)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})

    async def events(request):
        ev: asyncio.Event = request.app.state.changed
        client = request.client.host if request.client else "?"
        again = request.headers.get("last-event-id")

        async def stream():
            live.clients += 1
            logger.info("live stream %s from %s (%d connected)", "reconnected" if again else "opened", client,
                        live.clients, extra={"run_id": state.run_id})
            sent = -1
            try:
                yield "retry: 2000\n\n"
                while not live.closing:
                    if state.version != sent:
                        text = frame_text()
                        sent = cache["version"]
                        yield f"id: {sent}\nevent: frame\ndata: {text}\n\n"
                        continue
                    ev.clear()
                    try:        # woken by a new frame only (each wake-up takes the GIL from the line)
                        await asyncio.wait_for(ev.wait(), timeout=_HEARTBEAT_S)
                    except TimeoutError:
                        yield ": keep-alive\n\n"
            finally:
                live.clients -= 1
                logger.info("live stream from %s closed (%d connected)", client, live.clients,
                            extra={"run_id": state.run_id})

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

    routes = [Route("/", index), Route("/state.json", state_json), Route("/metrics", metrics),
              Route("/events", events), Route("/img/{key}.png", image), Route("/strip.png", strip),
              Mount("/static", app=StaticFiles(directory=STATIC), name="static")]
    for kind, a in sorted(state.assets.items()):
        if a.get("report_dir") and Path(a["report_dir"]).is_dir():
            routes.append(Mount(f"/reports/{kind}", app=StaticFiles(directory=a["report_dir"], html=True)))
    return Starlette(routes=routes, middleware=[Middleware(TokenGate, live=live)], lifespan=lifespan)
