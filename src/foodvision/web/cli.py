"""Command-line hooks of the live page: ``--serve`` options and ``foodvision serve RUN_DIR``.

This module imports no web library at import time (the run commands import it to add
their options); the server is built only when ``--serve`` is given.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import click

from foodvision._cliparams import FiniteFloat

__all__ = ["serve_options", "start_live", "finish_live", "serve"]

logger = logging.getLogger(__name__)


def serve_options(f):
    """Add ``--serve HOST:PORT``, ``--serve-public``, ``--serve-token`` and ``--serve-linger`` to a run command.

    The command receives them as keyword arguments ``serve``, ``serve_public``, ``serve_token``,
    ``serve_linger`` (collect them with ``**web``) and passes them to :func:`start_live`.
    """
    opts = [
        click.option("--serve", "serve", metavar="HOST:PORT", default=None,
                     help="Serve the live operator page (and /metrics) on HOST:PORT while the line runs, e.g. "
                          "127.0.0.1:8080 (port 0: any free port). Needs the 'web' extra."),
        click.option("--serve-public", "serve_public", is_flag=True,
                     help="Allow --serve on an address other than 127.0.0.1/::1/localhost (needs a token)."),
        click.option("--serve-token", "serve_token", default=None, metavar="TOKEN",
                     help="Access token of the page (default $FOODVISION_WEB_TOKEN); required with --serve-public."),
        click.option("--serve-linger", "serve_linger", type=FiniteFloat(min=0), default=0.0, show_default=True,
                     help="Keep serving the finished run this many seconds before exiting."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def start_live(web: dict[str, Any], *, run_id: str | None = None, assets: dict[str, Any] | None = None,
               echo=None):
    """Start the live page asked for by the ``--serve`` options (None without ``--serve``).

    The page is served by a child process (:class:`~foodvision.web.process.LivePage`): the
    line's process only pickles its events onto a pipe.  Its address is printed with ``echo``
    (default: to stderr, so that ``--json`` keeps stdout).

    Raises
    ------
    click.UsageError
        Bad ``--serve`` address, or the binding rule refuses it.
    """
    spec = web.get("serve")
    if not spec:
        return None
    from foodvision.io.sidecar import SidecarError
    from foodvision.web.process import LivePage
    from foodvision.web.server import parse_bind

    try:
        host, port = parse_bind(spec)
        live = LivePage(host, port, public=bool(web.get("serve_public")), token=web.get("serve_token"),
                        assets=assets, run_id=run_id)
        live.start()
    except (ValueError, ImportError, OSError, SidecarError) as exc:
        raise click.UsageError(f"--serve: {exc}") from None
    (echo or (lambda m: click.echo(m, err=True)))(f"live page: {live.url}  (metrics: {live.url.split('?')[0]}metrics)")
    return live


def finish_live(live, web: dict[str, Any], echo=None) -> None:
    """Let the page show the end of the run, linger ``--serve-linger`` seconds, and stop the server."""
    if live is None:
        return
    try:
        live.wait_finished(5.0)
        linger = float(web.get("serve_linger") or 0.0)
        if linger > 0:
            if echo is not None:
                echo(f"live page stays up {linger:g} s: {live.url}")
            time.sleep(linger)
    finally:
        live.stop()


def _replay(live, run_dir: Path) -> str:
    """Load a finished run into the server's state; returns the line."""
    import json

    from foodvision.web.observer import INTERVAL_BOUNDS_S, LATENCY_BOUNDS_MS, poultry_reason

    st = live.state
    if (run_dir / "summary.json").is_file():
        summary = json.loads((run_dir / "summary.json").read_text())
        meta = {"line": "walnut", "run_id": run_dir.name, "model_sha256": summary.get("model_sha256"),
                "threshold": summary.get("threshold")}
        st._reset(meta, None)
        from bisect import bisect_left

        lat = [0] * (len(LATENCY_BOUNDS_MS) + 1)
        audit = Path(summary.get("audit_log") or run_dir / "audit.jsonl")
        if not audit.is_file():
            audit = run_dir / "audit.jsonl"
        if audit.is_file():
            with open(audit) as f:
                for line in f:
                    try:
                        rec = json.loads(line)
                    except ValueError:
                        continue
                    rec = rec.get("record", rec) if isinstance(rec, dict) else {}
                    if rec.get("type") == "decision" and rec.get("latency_ms") is not None:
                        lat[bisect_left(LATENCY_BOUNDS_MS, float(rec["latency_ms"]))] += 1
        st.status = {"latency_counts": lat, "reject_reasons": summary.get("reject_reasons") or {}}
        line = "walnut"
    elif (run_dir / "inspection.json").is_file():
        summary = json.loads((run_dir / "inspection.json").read_text())
        products = json.loads((run_dir / "products.json").read_text()) if (run_dir / "products.json").is_file() else []
        meta = {"line": "poultry", "run_id": run_dir.name, "crops_dir": str(run_dir / "crops"),
                "n_ticks": summary.get("n_ticks"), "pitch_mm": summary.get("pitch_mm"),
                "belt_speed_m_s": summary.get("belt_speed_m_s")}
        st._reset(meta, None)
        reasons: dict[str, int] = {}
        for p in products:
            st._product(p)
            if p.get("decision") == "reject":
                for r in p.get("reasons") or ["other"]:
                    reasons[poultry_reason(r)] = reasons.get(poultry_reason(r), 0) + 1
        st.status = {"latency_counts": [0] * (len(INTERVAL_BOUNDS_S) + 1), "reject_reasons": reasons,
                     "tick": summary.get("n_ticks")}
        line = "poultry"
    else:
        raise click.UsageError(f"'{run_dir}' holds neither summary.json (a 'walnut sort' run folder) nor "
                               "inspection.json (a 'rig inspect' output folder)")
    st.summary = summary
    st.state = "finished"
    st.version += 1
    return line


@click.command("serve")
@click.argument("run_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--bind", "bind", default="127.0.0.1:8080", show_default=True, metavar="HOST:PORT",
              help="Address of the page (port 0: any free port).")
@click.option("--public", is_flag=True, help="Allow an address other than 127.0.0.1/::1/localhost (needs a token).")
@click.option("--token", default=None, help="Access token (default $FOODVISION_WEB_TOKEN); required with --public.")
@click.option("--seconds", type=FiniteFloat(min=0, min_open=True), default=None,
              help="Stop after this many seconds (default: serve until interrupted).")
def serve(run_dir: str, bind: str, public: bool, token: str | None, seconds: float | None) -> None:
    """Serve the operator page of a finished run (a 'walnut sort' run folder or a 'rig inspect' output)."""
    from foodvision.web.server import LiveServer, describe_asset, parse_bind

    rd = Path(run_dir)
    try:
        host, port = parse_bind(bind)
        assets = {}
        if (rd / "summary.json").is_file():
            import json

            s = json.loads((rd / "summary.json").read_text())
            m = s.get("model")
            assets["model"] = describe_asset(m if m and m != "default" and Path(m).is_file() else None,
                                             kind="model", sha256=s.get("model_sha256"),
                                             name=None if m and m != "default" else "default model")
        live = LiveServer(host, port, public=public, token=token, assets=assets, run_id=rd.name)
    except (ValueError, ImportError) as exc:
        raise click.UsageError(str(exc)) from None
    _replay(live, rd)
    try:
        live.start()
    except OSError as exc:
        raise click.UsageError(str(exc)) from None
    click.echo(f"{rd}: {live.url}  (metrics: {live.url.split('?')[0]}metrics); Ctrl-C to stop")
    try:
        t_end = time.monotonic() + seconds if seconds else None
        while t_end is None or time.monotonic() < t_end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        live.stop()
