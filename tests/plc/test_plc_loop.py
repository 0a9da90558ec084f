"""The whole loop in simulation: the twin's belt, the real protocol stack (OPC UA, Modbus TCP), the PLC simulator.

The accounting of the simulated belt uses what the PLC simulator actuated."""

import json

import pytest

from foodvision.io.audit import AuditLog, verify_audit_log
from foodvision.plc.loop import PlcSession, WalnutPlcActuator
from foodvision.sim.walnut_line import LineConfig
from foodvision.sorter.simulate import simulate_sort

#: accounting keys that must not depend on the transport
ACCOUNTING = ("fragments", "shells", "shell_escapes", "meats", "meat_lost", "mistimed_rejects", "off_centre_jets",
              "jets", "commands_not_executed", "rejected", "accepted", "shells_ejected", "meat_kept", "meat_kept_g",
              "meat_lost_g")
SECONDS, SEED = 0.8, 5
#: camera to nozzles 600 mm (600 ms of slack at 1 m/s): the sorter is never late even on a loaded machine, so
#: the accounting of a seed does not depend on the sorter's measured timing, only on the loop under test
FAR = LineConfig(nozzle_distance_mm=600.0)


def _run(model, proto, tmp_path, on_block=None, seconds=SECONDS, line_config=FAR):
    scheme = "opc.tcp" if proto == "opcua" else "modbus+tcp"
    sess = PlcSession(f"{scheme}://127.0.0.1:0", simulate=True, timeout_s=0.5, backoff_max_s=0.2)
    path = tmp_path / f"audit-{proto}.jsonl"
    try:
        with AuditLog(path, fsync=False) as audit:
            s = simulate_sort(seconds, SEED, model, audit=audit, line_config=line_config,
                              actuator=lambda line: WalnutPlcActuator(sess, line, audit=audit),
                              on_block=(lambda sorter, counts: on_block(sess, sorter)) if on_block else None)
    finally:
        sess.close()
    return s, sess.core, path


@pytest.fixture(scope="module")
def plain(model):
    return simulate_sort(SECONDS, SEED, model, line_config=FAR)


def test_modbus_and_opcua_give_the_accounting_of_the_plain_line(model, plain, tmp_path):
    runs = {p: _run(model, p, tmp_path) for p in ("modbus", "opcua")}
    assert plain["jets"] > 10 and plain["late_decisions"] == 0
    for proto, (s, core, path) in runs.items():
        assert {k: s[k] for k in ACCOUNTING} == {k: plain[k] for k in ACCOUNTING}, proto
        p = s["plc"]
        assert p["protocol"] == proto and p["late"] == p["failed_safe"] == p["reconnects"] == 0
        # every command arrived before its action count, none lost, none twice
        assert p["submitted"] == p["sent"] == p["acknowledged"] == p["actuated"] == plain["jets"]
        arrivals = [r for r in core.arrivals if r.kind == 1]
        assert len({r.action_id for r in arrivals}) == len(arrivals) == p["submitted"]
        assert all(r.status == "armed" and r.arrival_count <= r.action_count for r in arrivals)
        ids = [r.action.action_id for r in core.actuated]
        assert len(ids) == len(set(ids)) == p["submitted"]
        # ... and the audit log holds exactly what the PLC acknowledged
        assert verify_audit_log(path).ok
        logged = [json.loads(line) for line in path.read_text().splitlines()]
        cmds = [r for r in logged if r.get("type") == "plc_command" and r["action"]["type"] == "air_jet"]
        assert sorted((r["action"]["action_id"], r["arrival_count"], r["status"]) for r in cmds) == \
               sorted((r.action_id, r.arrival_count, r.status) for r in arrivals)
        assert p["audit_records"] >= len(cmds)
    assert {k: runs["modbus"][0][k] for k in ACCOUNTING} == {k: runs["opcua"][0][k] for k in ACCOUNTING}


def test_plc_restart_mid_run_fails_safe_and_recovers(model, tmp_path):
    """The PLC stops for some blocks and restarts; every affected region is dumped and counted."""
    state = {"block": 0, "stopped_at": None}

    def on_block(sess, sorter):
        state["block"] += 1
        if state["stopped_at"] is None and state["block"] >= 6 and sess.link.stats["acknowledged"] > 0:
            sess.simulator.stop()
            state["stopped_at"] = state["block"]
        elif state["stopped_at"] is not None and state["block"] == state["stopped_at"] + 8:
            sess.simulator.start()

    s, core, path = _run(model, "modbus", tmp_path, on_block, seconds=1.2, line_config=LineConfig())
    assert state["stopped_at"] is not None and core.epoch == 2
    p = s["plc"]
    assert p["plc_restarts"] == 1 and p["reconnects"] >= 1 and p["send_errors"] + p["lost"] >= 1
    assert p["failed_safe"] >= 1 and p["fallback_region_rejects"] == p["failed_safe"]
    # every command either actuated by the PLC or handled by the fallback; none executed twice
    assert p["actuated"] + p["fallback_region_rejects"] == p["submitted"] and p["unaccounted"] == 0
    ids = [r.action.action_id for r in core.actuated]
    assert len(ids) == len(set(ids))  # no action executed twice (idempotent ids across the reconnect)
    # an action the PLC executed just before it stopped, whose acknowledgement was lost with it, is
    # also covered by the fallback (the link cannot know it ran): executed >= acknowledged, and the
    # difference is among the failed-safe actions
    assert p["actuated"] <= len(ids) <= p["actuated"] + p["failed_safe"]
    assert {r.epoch for r in core.actuated} <= {1, 2} and any(r.epoch == 2 for r in core.actuated)
    assert s["jets"] == s["plc"]["submitted"]
    states = [(c["state"], c["reason"]) for c in p["status_changes"]]
    assert ("fail_safe", "lost") in states and p["line_status"]["state"] == "running"
    assert verify_audit_log(path).ok
    logged = [json.loads(line) for line in path.read_text().splitlines()]
    assert any(r.get("type") == "plc_link" and r["event"] == "reconnected" for r in logged)
    assert sum(1 for r in logged if r.get("type") == "plc_command" and r.get("failed_safe") in ("lost", "late")) \
        == p["failed_safe"]
