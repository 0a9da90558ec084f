"""``foodvision plc``: the PLC simulator for people, and the ``--plc`` option of the run commands."""

from __future__ import annotations

import signal
import sys
import threading
import time

import click

from foodvision._cliparams import FiniteFloat

__all__ = ["plc", "simulate", "plc_option", "missing_extra"]


def missing_extra(exc: ImportError) -> click.ClickException:
    """The error for a missing optional dependency of the PLC link."""
    return click.ClickException(str(exc) if "foodvision[plc]" in str(exc) else
                                f"the PLC link needs the optional dependencies asyncua and pymodbus ({exc}): "
                                "install them with  pip install 'foodvision[plc]'")


def check_uri(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """Click callback: validate ``--plc URI`` early."""
    if value is None:
        return None
    from foodvision.plc.link import parse_plc_uri, require_stack

    try:
        require_stack(parse_plc_uri(value)[0])
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    except ImportError as exc:
        raise missing_extra(exc) from None
    return value


def plc_option(f):
    """The ``--plc URI`` option (shared by ``walnut sort`` and ``rig inspect``)."""
    return click.option("--plc", "plc_uri", default=None, metavar="URI", callback=check_uri,
                        help="Send every reject to the PLC at URI (opc.tcp://HOST:PORT or modbus+tcp://HOST:PORT). "
                             "With --simulate a PLC simulator is served at URI by a child process (port 0: a free "
                             "port) and driven by the simulated belt. --json gains 'plc'.")(f)


def check_scada(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[str, int] | None:
    """Click callback: ``--scada HOST:PORT`` -> ``(host, port)``."""
    if value is None:
        return None
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise click.BadParameter(f"expected HOST:PORT (e.g. 127.0.0.1:4841; port 0: a free one), got {value!r}")
    try:
        from foodvision.plc.stack import require_stack

        require_stack("opcua")
    except ImportError as exc:
        raise missing_extra(exc) from None
    return host, int(port)


def scada_option(f):
    """The ``--scada HOST:PORT`` option (shared by ``walnut sort`` and ``rig inspect``)."""
    return click.option("--scada", "scada_at", default=None, metavar="HOST:PORT", callback=check_scada,
                        help="Publish the line's supervisory state (state, throughput, rejects by reason, p99 "
                             "latency, model and calibration hashes, last error) as an OPC UA server at "
                             "HOST:PORT for SCADA (address space in docs/plc.md). --json gains 'scada'.")(f)


def start_scada(at: tuple[str, int] | None, console=None):
    """The started :class:`~foodvision.plc.scada.ScadaServer` of ``--scada`` (None without it)."""
    if at is None:
        return None
    from foodvision.plc.scada import ScadaServer

    try:
        server = ScadaServer(at[0], at[1]).start()
    except (OSError, RuntimeError) as exc:
        raise click.UsageError(f"--scada {at[0]}:{at[1]}: {exc}") from None
    if console is not None:
        console.print(f"SCADA state at {server.url} (namespace {ScadaServer.NAMESPACE})")
    return server


def stop_scada(server) -> dict | None:
    """Stop the ``--scada`` server; its last published state for the run's summary."""
    if server is None:
        return None
    state = server.snapshot()
    server.stop()
    return {"url": server.url, "namespace": server.NAMESPACE, "state": state}


@click.group("plc")
def plc() -> None:
    """PLC link: simulator servers (OPC UA, Modbus TCP) for tests and commissioning."""


@plc.command("simulate")
@click.option("--protocol", type=click.Choice(["opcua", "modbus"]), required=True, help="Protocol to serve.")
@click.option("--host", default="127.0.0.1", show_default=True, help="Interface to bind.")
@click.option("--port", type=click.IntRange(0, 65535), required=True, help="TCP port (0: a free one, printed).")
@click.option("--line-rate", type=FiniteFloat(min=0), default=5000.0, show_default=True,
              help="Free-running encoder, ticks per second (0: only driven by the client's Drive).")
@click.option("--seconds", type=FiniteFloat(min=0), default=0.0, show_default=True,
              help="Stop after this many seconds (0: run until interrupted).")
def simulate(protocol: str, host: str, port: int, line_rate: float, seconds: float) -> None:
    """Serve a PLC simulator: an encoder counter, actions executed at their counts, everything recorded."""
    try:
        from foodvision.plc.simulator import PlcCore, PlcSimulator

        sim = PlcSimulator(protocol, host, port, core=PlcCore(line_rate=line_rate))
        sim.start()
    except ImportError as exc:
        raise missing_extra(exc) from None
    except (OSError, RuntimeError, TimeoutError) as exc:
        raise click.ClickException(str(exc)) from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, lambda *_: stop.set())
        except ValueError:          # not the main thread (e.g. under a test runner)
            pass
    click.echo(f"PLC simulator ({protocol}) at {sim.uri}; encoder {line_rate:g} ticks/s; Ctrl-C to stop", err=True)
    click.echo(sim.uri)
    sys.stdout.flush()
    t_end = time.monotonic() + seconds if seconds > 0 else None
    last = 0
    try:
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            stop.wait(0.5)
            n = len(sim.core.arrivals)
            if n != last:
                click.echo(f"count {sim.core.count}: {n} actions received, {len(sim.core.actuated)} actuated, "
                           f"{sim.core.pending} armed", err=True)
                last = n
    finally:
        sim.stop()
    click.echo(f"stopped: {len(sim.core.arrivals)} actions received, {len(sim.core.actuated)} actuated", err=True)
