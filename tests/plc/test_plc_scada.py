"""SCADA state: read back over a real OPC UA client and a real Modbus TCP client."""

import asyncio
import json
import time

from foodvision.plc.scada import STATE_CODES, ScadaServer


async def _read_opcua(url):
    from asyncua import Client

    async with Client(url, timeout=5) as c:
        idx = await c.get_namespace_index(ScadaServer.NAMESPACE)
        out = {}
        for name in ("State", "Line", "Processed", "Rejected", "RejectsByReason", "LatencyP99Ms", "ModelSha256",
                     "CalibrationSha256", "LastError"):
            out[name] = await c.get_node(f"ns={idx};s=Line.{name}").read_value()
        return out


def _until(fn, ok, timeout=120.0):
    end = time.monotonic() + timeout
    while True:
        v = fn()
        if ok(v) or time.monotonic() > end:
            return v
        time.sleep(0.1)


def test_scada_namespace_and_input_registers_follow_the_line():
    from pymodbus.client import ModbusTcpClient

    from foodvision.plc.modbus import registers_to_words

    with ScadaServer(modbus_port=0, period_s=0.05) as scada:
        scada.run_start({"line": "walnut", "model_sha256": "ab" * 32, "line_rate_hz": 5000.0})
        scada.status({"state": "running", "tick": 10_000, "fragments": 400, "rejected": 90,
                      "reject_reasons": {"shell": 80, "late": 10}})
        v = _until(lambda: asyncio.run(_read_opcua(scada.url)), lambda v: v["Processed"] == 400)
        assert v["State"] == "running" and v["Line"] == "walnut" and v["Rejected"] == 90
        assert json.loads(v["RejectsByReason"]) == {"late": 10, "shell": 80} and v["ModelSha256"] == "ab" * 32
        c = ModbusTcpClient("127.0.0.1", port=scada.modbus_port, timeout=2)
        assert c.connect()
        try:
            words = registers_to_words(c.read_input_registers(0, count=10, device_id=1).registers)
            assert words[:3] == [STATE_CODES["running"], 400, 90] and words[3] == 200_000   # 200 /s x 1000
            scada.error("camera timeout")
            scada.run_end({"fragments": 500, "rejected": 100, "latency_ms_p99": 12.5, "belt_seconds": 2.5,
                           "fragments_per_s": 300.0, "reject_reasons": {"shell": 100}})
            v = _until(lambda: asyncio.run(_read_opcua(scada.url)), lambda v: v["State"] == "stopped")
            assert v["Processed"] == 500 and v["LatencyP99Ms"] == 12.5 and v["LastError"] == "camera timeout"
            words = registers_to_words(c.read_input_registers(0, count=10, device_id=1).registers)
            assert words[0] == STATE_CODES["stopped"] and words[4] == 12_500
            assert c.write_register(0, 1, device_id=1).isError()          # read-only
        finally:
            c.close()
