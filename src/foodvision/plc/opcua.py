"""OPC UA transport of line actions (``asyncua``): client and the simulator's server.

The vision computer is an OPC UA *client* of the PLC's server; it calls a
method of the PLC object for every action.  Node ids are those of
:class:`OpcUaNodes` (defaults below, namespace ``urn:foodvision:plc``, index
2) and can be set to match a PLC's address space:

=============================  ========  ==============================================
node id (default)              class     meaning
=============================  ========  ==============================================
``ns=2;s=PLC``                 Object    the line controller
``ns=2;s=PLC.Submit``          Method    in: 8 UInt32 (one action frame,
                                         :func:`foodvision.plc.actions.encode`);
                                         out: status (UInt32: 1 armed, 2 duplicate,
                                         3 late, 4 invalid), encoder count at arrival
                                         (UInt32), epoch (UInt32)
``ns=2;s=PLC.EncoderCount``    Variable  UInt32, the encoder count
``ns=2;s=PLC.Epoch``           Variable  UInt32, increments at every PLC restart
``ns=2;s=PLC.Drive``           Method    simulation only: in count, rate (UInt32)
=============================  ========  ==============================================

Security: the simulator serves ``None`` security on 127.0.0.1; a production
PLC would be configured with a signed and encrypted policy (the client's
``security`` string, e.g. ``"Basic256Sha256,SignAndEncrypt,cert.pem,key.pem"``).
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass
from typing import Any

from foodvision.plc.actions import FRAME_WORDS, Action, encode

__all__ = ["OpcUaNodes", "OpcUaTransport", "serve_plc"]


@dataclass(frozen=True)
class OpcUaNodes:
    """Node ids of the PLC interface (strings as in ``ns=2;s=PLC.Submit``)."""

    namespace_uri: str = "urn:foodvision:plc"
    plc: str = "ns=2;s=PLC"
    submit: str = "ns=2;s=PLC.Submit"
    count: str = "ns=2;s=PLC.EncoderCount"
    epoch: str = "ns=2;s=PLC.Epoch"
    drive: str = "ns=2;s=PLC.Drive"

    def __post_init__(self) -> None:
        from asyncua import ua

        for name in ("plc", "submit", "count", "epoch", "drive"):
            v = getattr(self, name)
            try:
                ua.NodeId.from_string(v)
            except Exception as exc:  # noqa: BLE001 - asyncua raises several types
                raise ValueError(f"OpcUaNodes.{name} must be an OPC UA node id such as 'ns=2;s=PLC.Submit', "
                                 f"got {v!r} ({exc})") from None


def _val(v: Any) -> Any:
    return v.Value if hasattr(v, "Value") else v


@contextlib.asynccontextmanager
async def serve_plc(core: Any, host: str, port: int, nodes: OpcUaNodes | None = None):
    """Serve ``core`` (:class:`~foodvision.plc.simulator.PlcCore`) over OPC UA while the context is open."""
    from asyncua import Server, ua

    from foodvision._log import quiet_library

    quiet_library("asyncua")
    n = nodes or OpcUaNodes()
    server = Server()
    await server.init()
    server.set_endpoint(f"opc.tcp://{host}:{int(port)}/")
    server.set_server_name("foodvision PLC simulator")
    server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
    await server.register_namespace(n.namespace_uri)
    U32 = ua.VariantType.UInt32
    plc = await server.nodes.objects.add_object(ua.NodeId.from_string(n.plc), "PLC")
    count_var = await plc.add_variable(ua.NodeId.from_string(n.count), "EncoderCount", ua.Variant(0, U32))
    epoch_var = await plc.add_variable(ua.NodeId.from_string(n.epoch), "Epoch", ua.Variant(core.epoch, U32))

    async def submit(parent: Any, *args: Any) -> list:
        words = [int(_val(a)) for a in args]
        status, arrival, epoch = core.submit(words)
        return [ua.Variant(status, U32), ua.Variant(arrival & 0xFFFFFFFF, U32), ua.Variant(epoch, U32)]

    async def drive(parent: Any, tick: Any, rate: Any) -> list:
        core.drive(int(_val(tick)), float(_val(rate)))
        return []

    await plc.add_method(ua.NodeId.from_string(n.submit), "Submit", submit, [U32] * FRAME_WORDS, [U32, U32, U32])
    await plc.add_method(ua.NodeId.from_string(n.drive), "Drive", drive, [U32, U32], [])
    await server.start()

    async def publish() -> None:
        while True:
            await count_var.write_value(ua.Variant(core.count & 0xFFFFFFFF, U32))
            await epoch_var.write_value(ua.Variant(core.epoch, U32))
            await asyncio.sleep(0.01)

    task = asyncio.ensure_future(publish())
    try:
        yield server
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await task
        await server.stop()


class OpcUaTransport:
    """Client side: call the PLC's ``Submit`` method for every action (synchronous; runs its own event loop).

    Parameters
    ----------
    url : str
        ``opc.tcp://HOST:PORT[/path]``.
    nodes : OpcUaNodes, optional
    timeout_s : float
        Per-request timeout.
    """

    protocol = "opcua"

    def __init__(self, url: str, nodes: OpcUaNodes | None = None, *, timeout_s: float = 2.0) -> None:
        self.url = str(url)
        self.nodes = nodes or OpcUaNodes()
        self.timeout_s = float(timeout_s)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._client: Any = None
        self._plc = self._submit = self._count = self._drive = self._epoch = None

    def _run(self, coro: Any) -> Any:
        if self._loop is None:
            self._loop = asyncio.new_event_loop()
        return self._loop.run_until_complete(asyncio.wait_for(coro, self.timeout_s * 2))

    def connect(self) -> int:
        """Open a session; return the PLC's epoch.  Raises ``ConnectionError`` when unreachable."""
        import logging

        from asyncua import Client, ua

        from foodvision._log import quiet_library

        quiet_library("asyncua", logging.ERROR)   # its warnings about the simulator's None security are expected
        self.close()

        async def go() -> int:
            c = Client(self.url, timeout=self.timeout_s)
            await c.connect()
            self._client = c
            self._plc = c.get_node(ua.NodeId.from_string(self.nodes.plc))
            self._submit = ua.NodeId.from_string(self.nodes.submit)
            self._drive = ua.NodeId.from_string(self.nodes.drive)
            self._count = c.get_node(ua.NodeId.from_string(self.nodes.count))
            self._epoch = c.get_node(ua.NodeId.from_string(self.nodes.epoch))
            return int(await self._epoch.read_value())

        try:
            return self._run(go())
        except Exception as exc:  # noqa: BLE001 - any failure to open a session is "unreachable"
            self.close()
            raise ConnectionError(f"no OPC UA server at {self.url}: {exc}") from exc

    def send(self, action: Action) -> tuple[int, int, int]:
        """Call ``Submit`` with one action frame: ``(status, arrival_count, epoch)``."""
        from asyncua import ua

        if self._client is None:
            raise ConnectionError("not connected")
        args = [ua.Variant(int(w), ua.VariantType.UInt32) for w in encode(action)]
        try:
            out = self._run(self._plc.call_method(self._submit, *args))
        except Exception as exc:  # noqa: BLE001 - transport errors of every kind
            raise ConnectionError(f"OPC UA call failed: {exc!r}") from exc
        status, arrival, epoch = (int(v) for v in out)
        return status, arrival, epoch

    def read_count(self) -> int:
        if self._client is None:
            raise ConnectionError("not connected")
        try:
            return int(self._run(self._count.read_value()))
        except Exception as exc:  # noqa: BLE001
            raise ConnectionError(f"OPC UA read failed: {exc!r}") from exc

    def drive(self, tick: int, rate: float = 0.0) -> None:
        from asyncua import ua

        if self._client is None:
            raise ConnectionError("not connected")
        U32 = ua.VariantType.UInt32
        try:
            self._run(self._plc.call_method(self._drive, ua.Variant(int(tick), U32), ua.Variant(int(rate), U32)))
        except Exception as exc:  # noqa: BLE001
            raise ConnectionError(f"OPC UA call failed: {exc!r}") from exc

    def close(self) -> None:
        if self._client is not None:
            c, self._client = self._client, None
            with contextlib.suppress(Exception):
                self._run(c.disconnect())
        if self._loop is not None and self._client is None:
            loop, self._loop = self._loop, None
            with contextlib.suppress(Exception):
                loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()
