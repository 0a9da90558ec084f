"""``foodvision demo`` section: the walnut sorter's rejects through the PLC simulator, over both protocols."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["run"]


def run(console: Any, out: Path, seed: int, quick: bool) -> dict:
    """Sort ``1`` (quick) or ``3`` seconds of belt with every fire command sent to a PLC simulator.

    Runs the plain line (its own valves) and then the same seed through Modbus TCP
    and OPC UA, with the PLC restarted mid-run on the Modbus run, and prints the
    accounting, which uses what the PLC simulator actuated.
    """
    from rich.table import Table

    from foodvision.io.atomic import atomic_write_json
    from foodvision.io.audit import AuditLog, verify_audit_log
    from foodvision.plc.loop import PlcSession, WalnutPlcActuator
    from foodvision.sorter.simulate import simulate_sort
    from foodvision.sorter.training import default_model

    out = Path(out)
    model, _ = default_model(seed=0, log=lambda m: console.print(m))
    seconds = 1.0 if quick else 3.0
    rows: dict[str, dict] = {"plain valves": simulate_sort(seconds, seed, model)}
    for proto, scheme in (("modbus", "modbus+tcp"), ("opcua", "opc.tcp")):
        sess = PlcSession(f"{scheme}://127.0.0.1:0", simulate=True, timeout_s=0.5, backoff_max_s=0.2)
        blocks: dict[str, Any] = {"n": 0, "stop": None}

        def restart(sorter: Any, counts: dict, sess: PlcSession = sess, proto: str = proto,
                    blocks: dict[str, Any] = blocks) -> None:
            # the PLC stops (once the link is up) for 8 blocks, then starts again
            blocks["n"] += 1
            if proto != "modbus":
                return
            if blocks["stop"] is None and blocks["n"] >= 8 and sess.link.stats["acknowledged"] > 0:
                sess.simulator.stop()
                blocks["stop"] = blocks["n"]
            elif blocks["stop"] is not None and blocks["n"] == blocks["stop"] + 8:
                sess.simulator.start()

        path = out / f"audit-{proto}.jsonl"
        try:
            with AuditLog(path, fsync=False) as audit:
                s = simulate_sort(seconds, seed, model, audit=audit, on_block=restart,
                                  actuator=lambda line, sess=sess: WalnutPlcActuator(sess, line, audit=audit))
        finally:
            sess.close()
        s["plc"]["audit_ok"] = verify_audit_log(path).ok
        rows[f"{proto} (PLC restarted)" if proto == "modbus" else proto] = s
    t = Table(title=f"Rejects through the PLC simulator: {seconds:g} s of belt, seed {seed}")
    for h in ("run", "fragments", "shell escapes", "meat lost", "jets", "sent", "acknowledged", "late", "failed safe",
              "reconnects", "p99 ms"):
        t.add_column(h, justify="right")
    for name, s in rows.items():
        p = s.get("plc") or {}
        t.add_row(name, str(s["fragments"]), str(s["shell_escapes"]), str(s["meat_lost"]), str(s["jets"]),
                  *(str(p.get(k, "-")) for k in ("sent", "acknowledged", "late", "failed_safe", "reconnects")),
                  f"{p['latency_ms_p99']:.2f}" if p.get("latency_ms_p99") is not None else "-")
    console.print(t)
    result = {name: {k: s.get(k) for k in ("fragments", "shell_escapes", "meat_lost", "jets", "late_decisions")} | (
        {"plc": {k: s["plc"][k] for k in ("protocol", "sent", "acknowledged", "late", "failed_safe", "reconnects",
                                            "line_status", "audit_ok")}} if "plc" in s else {})
        for name, s in rows.items()}
    atomic_write_json(out / "summary.json", result)
    return result
