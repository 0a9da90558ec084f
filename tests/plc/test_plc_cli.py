"""The command line: ``walnut sort --simulate --plc``, ``rig inspect --plc [--simulate]``, ``plc simulate``."""

import json
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner
from fillet_pass import record_fillet_pass

from foodvision.plc.simulator import free_port


@pytest.fixture(scope="module")
def model_path(model, tmp_path_factory):
    p = tmp_path_factory.mktemp("model") / "m.skops"
    model.save(p)
    return p


@pytest.mark.parametrize("scheme", ["modbus+tcp", "opc.tcp"])
def test_walnut_sort_through_the_plc_simulator(model_path, tmp_path, scheme):
    from foodvision.sorter.cli import sort

    res = CliRunner().invoke(sort, ["--simulate", "--seconds", "0.5", "--seed", "2", "--model", str(model_path),
                                    "--json", "--out", str(tmp_path), "--plc", f"{scheme}://127.0.0.1:0",
                                    "--nozzle-distance-mm", "600"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output.strip().splitlines()[-1])
    p = s["plc"]
    assert set(p) >= {"protocol", "sent", "acknowledged", "late", "failed_safe", "reconnects"}
    assert p["protocol"] == ("opcua" if scheme == "opc.tcp" else "modbus")
    assert p["sent"] == p["acknowledged"] == p["actuated"] == s["jets"] > 0 and p["failed_safe"] == 0
    log = [json.loads(x) for x in open(s["audit_log"])]
    assert sum(r.get("type") == "plc_command" for r in log) == p["sent"]


def test_bad_plc_uri_is_a_usage_error(tmp_path):
    from foodvision.sorter.cli import sort

    res = CliRunner().invoke(sort, ["--simulate", "--plc", "http://x:1", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "opc.tcp://HOST:PORT" in res.output


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return record_fillet_pass(tmp_path_factory.mktemp("rec"), 3)


def test_rig_inspect_through_the_plc_simulator(recording, tmp_path):
    from foodvision.xray.cli import inspect

    res = CliRunner().invoke(inspect, [str(recording), "--rig", str(recording / "truth.json"), "--json", "--no-report",
                                       "--out", str(tmp_path / "o"), "--plc", "modbus+tcp://127.0.0.1:0", "--simulate"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output.strip().splitlines()[-1])
    p = s["plc"]
    assert p["protocol"] == "modbus" and p["failed_safe"] == 0 and s["rejected"] >= 1
    assert p["sent"] == p["acknowledged"] == s["rejected"] == p["products_rejected_by_plc"]
    from foodvision.io.audit import verify_audit_log

    assert verify_audit_log(p["audit_log"]).ok


def test_rig_inspect_with_the_plc_lost_runs_fail_safe_and_exits_0(recording, tmp_path):
    """Nothing listens at the PLC's address: every reject stops its product, the run still ends normally."""
    from foodvision.xray.cli import inspect

    port = free_port()
    res = CliRunner().invoke(inspect, [str(recording), "--rig", str(recording / "truth.json"), "--json", "--no-report",
                                       "--out", str(tmp_path / "o"), "--plc", f"opc.tcp://127.0.0.1:{port}"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output.strip().splitlines()[-1])
    p = s["plc"]
    assert p["sent"] == p["acknowledged"] == 0 and s["rejected"] >= 1
    assert p["failed_safe"] == p["products_stopped"] == s["rejected"]
    assert p["line_status"] == {"state": "fail_safe", "reason": "lost"} and p["last_error"]
    assert all(x["reason"] == "lost" for x in p["stopped"])


def test_plc_simulate_command_serves_until_its_time_is_up():
    from foodvision.plc.actions import AirJet
    from foodvision.plc.link import connect_transport

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "foodvision", "plc", "simulate", "--protocol", "modbus",
                             "--port", str(port), "--line-rate", "0", "--seconds", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        uri = proc.stdout.readline().strip()
        assert uri == f"modbus+tcp://127.0.0.1:{port}"
        t = connect_transport(uri)
        for _ in range(100):
            try:
                t.connect()
                break
            except ConnectionError:
                time.sleep(0.1)
        t.drive(100)
        assert t.read_count() == 100
        assert t.send(AirJet(1, 0, 3, 500, 600)) == (1, 100, 1)
        t.close()
    finally:
        proc.terminate()
        proc.wait(30)


def test_walnut_sort_publishes_its_state_for_scada(model_path, tmp_path):
    """``--scada HOST:PORT``: a real OPC UA client reads the running line's state; the summary has the last one."""
    import asyncio
    import threading
    import time

    from test_plc_scada import _read_opcua

    from foodvision.plc.simulator import free_port
    from foodvision.sorter.cli import sort

    port = free_port("127.0.0.1")
    seen: list[dict] = []
    done = threading.Event()

    def watch():
        end = time.monotonic() + 120
        while not done.is_set() and time.monotonic() < end:
            try:
                v = asyncio.run(_read_opcua(f"opc.tcp://127.0.0.1:{port}/"))
                seen.append(v)
                if v["State"] == "running" and v["Processed"] > 0:
                    return
            except Exception:  # noqa: BLE001 - not up yet, or already stopped
                pass
            time.sleep(0.05)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    try:
        res = CliRunner().invoke(sort, ["--simulate", "--seconds", "3", "--seed", "2", "--model", str(model_path),
                                        "--json", "--out", str(tmp_path), "--scada", f"127.0.0.1:{port}"])
    finally:
        done.set()
        t.join(30)
    assert res.exit_code == 0, res.output
    s = json.loads(res.output.strip().splitlines()[-1])
    assert s["scada"]["url"] == f"opc.tcp://127.0.0.1:{port}/"
    st = s["scada"]["state"]
    assert st["State"] == "stopped" and st["Processed"] == s["fragments"] and st["Rejected"] == s["rejected"]
    assert st["ModelSha256"] == s["model_sha256"]
    assert any(v["State"] == "running" and v["Processed"] > 0 for v in seen), seen[-3:]
    res = CliRunner().invoke(sort, ["--simulate", "--scada", "nowhere", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "HOST:PORT" in res.output


def test_rig_inspect_publishes_its_state_for_scada(recording, tmp_path):
    from foodvision.xray.cli import inspect

    res = CliRunner().invoke(inspect, [str(recording), "--rig", str(recording / "truth.json"), "--json", "--no-report",
                                       "--out", str(tmp_path / "o"), "--scada", "127.0.0.1:0"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output.strip().splitlines()[-1])
    st = s["scada"]["state"]
    assert s["scada"]["url"].startswith("opc.tcp://127.0.0.1:")
    assert st["State"] == "stopped" and st["Line"] == "poultry" and st["Processed"] == s["products"]
    assert st["Rejected"] == s["rejected"] >= 1
