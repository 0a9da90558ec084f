"""Supervisory state for SCADA: an OPC UA server namespace (and optionally Modbus input registers).

:class:`ScadaServer` is a :class:`~foodvision.io.observers.LineObserver`: pass
it in ``observers=[...]`` of :func:`~foodvision.sorter.simulate.simulate_sort`
or :func:`~foodvision.xray.run.inspect_recording`.  It keeps the line's state
from the observer events and publishes it every ``period_s`` from a thread of
its own; the line never waits for it.

OPC UA address space (namespace ``urn:foodvision:scada``, object ``Line``;
node ids ``ns=<index>;s=Line.<name>``):

====================  ========  ==============================================
name                  type      meaning
====================  ========  ==============================================
State                 String    ``idle``, ``running``, ``fail_safe``, ``stopped``
Line                  String    ``walnut`` or ``poultry``
Processed             UInt64    objects (fragments, products) decided
Rejected              UInt64    objects rejected
Throughput            Double    objects per second of belt (walnut) or of run
RejectsByReason       String    JSON object ``{reason: count}``
LatencyP99Ms          Double    p99 decision latency, ms (walnut, when known)
ModelSha256           String    SHA-256 of the model in use
CalibrationSha256     String    SHA-256 of the rig calibration in use
LastError             String    last error or fail-safe reason ("" if none)
Updated               Double    seconds since the run started
====================  ========  ==============================================

Modbus input registers (optional, ``modbus_port``; 32-bit values in two
registers, high word first): 0 state code (0 idle, 1 running, 2 fail_safe,
3 stopped), 2 processed, 4 rejected, 6 throughput x 1000, 8 p99 latency in
microseconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from typing import Any

from foodvision.io.observers import LineObserver
from foodvision.plc._serving import ServerThread

__all__ = ["ScadaServer", "STATE_CODES"]

STATE_CODES = {"idle": 0, "running": 1, "fail_safe": 2, "stopped": 3}


class ScadaServer(ServerThread, LineObserver):
    """Publish the line's supervisory state over OPC UA (and optionally Modbus TCP input registers).

    Parameters
    ----------
    host : str
    port : int
        OPC UA port (0: a free one; read :attr:`port`).
    modbus_port : int, optional
        Also serve the Modbus input registers on this port (0: a free one).
    period_s : float
        Publication period.
    plc_link : PlcLink, optional
        Its line status (fail-safe and why) is part of the state.
    """

    NAMESPACE = "urn:foodvision:scada"

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, modbus_port: int | None = None,
                 period_s: float = 0.1, plc_link: Any = None) -> None:
        from foodvision.plc.simulator import free_port

        self.host = str(host)
        self.port = int(port) or free_port(self.host)
        self.modbus_port = None if modbus_port is None else (int(modbus_port) or free_port(self.host))
        self.period_s = float(period_s)
        self.plc_link = plc_link
        self._lock = threading.Lock()
        self._t0 = time.perf_counter()
        self._rate = 0.0
        self.state: dict[str, Any] = {"State": "idle", "Line": "", "Processed": 0, "Rejected": 0,
                                      "Throughput": 0.0, "RejectsByReason": "{}", "LatencyP99Ms": 0.0,
                                      "ModelSha256": "", "CalibrationSha256": "", "LastError": "", "Updated": 0.0}
        self._init_thread()

    @property
    def url(self) -> str:
        return f"opc.tcp://{self.host}:{self.port}/"

    # ------------------------------------------------------------------ observer events
    def _update(self, **kv: Any) -> None:
        with self._lock:
            self.state.update(kv)
            self.state["Updated"] = time.perf_counter() - self._t0
            if self.plc_link is not None:
                ls = self.plc_link.line_status
                if ls["state"] == "fail_safe" and self.state["State"] == "running":
                    self.state["State"] = "fail_safe"
                    self.state["LastError"] = f"PLC: {ls['reason']}"

    def run_start(self, meta: dict[str, Any]) -> None:
        self._t0 = time.perf_counter()
        self._rate = float(meta.get("line_rate_hz") or 0.0)
        self._update(State="running", Line=str(meta.get("line", "")),
                     ModelSha256=str(meta.get("model_sha256") or ""),
                     CalibrationSha256=str(meta.get("rig_sha256") or ""))

    def status(self, state: dict[str, Any]) -> None:
        n = int(state.get("fragments", state.get("products", 0)) or 0)
        dt = max(time.perf_counter() - self._t0, 1e-9)
        rate = self._rate
        thr = n / (int(state["tick"]) / rate) if rate and state.get("tick") else n / dt
        self._update(State="running", Processed=n, Rejected=int(state.get("rejected", 0) or 0), Throughput=float(thr),
                     RejectsByReason=json.dumps(state.get("reject_reasons") or {}, sort_keys=True))

    def run_end(self, summary: dict[str, Any]) -> None:
        lat = summary.get("latency_ms_p99")
        n = summary.get("fragments", summary.get("products", 0)) or 0
        kv: dict[str, Any] = {"State": "stopped", "Processed": int(n), "Rejected": int(summary.get("rejected") or 0)}
        if lat is not None:
            kv["LatencyP99Ms"] = float(lat)
        if summary.get("fragments_per_s") is not None and summary.get("belt_seconds"):
            kv["Throughput"] = float(summary["fragments"]) / float(summary["belt_seconds"])
        if summary.get("reject_reasons") is not None:
            kv["RejectsByReason"] = json.dumps(summary["reject_reasons"], sort_keys=True)
        self._update(**kv)

    def error(self, message: str) -> None:
        """Record an error (shown in ``LastError``)."""
        self._update(LastError=str(message)[:500])

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return dict(self.state)

    # ------------------------------------------------------------------ server thread
    def start(self, timeout: float = 30.0) -> ScadaServer:
        """Start the servers; returns self."""
        if not self._launch("scada", timeout) or self._error is not None:
            err = self._error
            self.stop()
            raise RuntimeError(f"SCADA server could not start on {self.host}:{self.port}: {err}")
        return self

    def stop(self, timeout: float = 10.0) -> None:
        self._shutdown(timeout)

    async def _serve(self) -> None:
        import logging

        from asyncua import Server, ua

        from foodvision._log import quiet_library

        quiet_library("asyncua", logging.ERROR)
        self._stop = asyncio.Event()
        server = Server()
        await server.init()
        server.set_endpoint(self.url)
        server.set_server_name("foodvision SCADA")
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        idx = await server.register_namespace(self.NAMESPACE)
        line = await server.nodes.objects.add_object(ua.NodeId("Line", idx), "Line")
        types = {"Processed": ua.VariantType.UInt64, "Rejected": ua.VariantType.UInt64,
                 "Throughput": ua.VariantType.Double, "LatencyP99Ms": ua.VariantType.Double,
                 "Updated": ua.VariantType.Double}
        nodes = {}
        for name, v in self.snapshot().items():
            vt = types.get(name, ua.VariantType.String)
            nodes[name] = (await line.add_variable(ua.NodeId(f"Line.{name}", idx), name, ua.Variant(v, vt)), vt)
        await server.start()
        modbus_ctx = self._modbus() if self.modbus_port is not None else contextlib.nullcontext()
        try:
            async with modbus_ctx:
                self._ready.set()
                while not self._stop.is_set():
                    for name, v in self.snapshot().items():
                        node, vt = nodes[name]
                        await node.write_value(ua.Variant(v, vt))
                    with contextlib.suppress(asyncio.TimeoutError):
                        await asyncio.wait_for(self._stop.wait(), self.period_s)
        finally:
            await server.stop()

    @contextlib.asynccontextmanager
    async def _modbus(self):
        from pymodbus.server import ModbusTcpServer
        from pymodbus.simulator import DataType, SimData, SimDevice

        from foodvision.plc.modbus import words_to_registers

        async def action(function_code, start_address, address, count, current_registers, set_values):
            if set_values is not None:
                from pymodbus.constants import ExcCodes

                return ExcCodes.ILLEGAL_FUNCTION          # read-only
            s = self.snapshot()
            words = [STATE_CODES.get(s["State"], 0), s["Processed"], s["Rejected"], int(s["Throughput"] * 1000),
                     int(s["LatencyP99Ms"] * 1000)]
            regs = words_to_registers([w & 0xFFFFFFFF for w in words])
            current_registers[0:len(regs)] = regs
            return None

        dev = SimDevice(id=1, simdata=[SimData(0, count=16, values=0, datatype=DataType.REGISTERS)], action=action)
        server = ModbusTcpServer(dev, address=(self.host, self.modbus_port))
        await server.serve_forever(background=True)
        try:
            yield server
        finally:
            await server.shutdown()
