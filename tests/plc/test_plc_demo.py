"""The demo section and the command group."""

import io

from click.testing import CliRunner
from rich.console import Console


def test_demo_section_runs_both_protocols_with_a_restart(model, tmp_path, monkeypatch):
    import foodvision.sorter.training as training
    from foodvision.plc import _demo

    monkeypatch.setattr(training, "default_model", lambda seed=0, log=None: (model, tmp_path / "m.skops"))
    buf = io.StringIO()
    res = _demo.run(Console(file=buf, width=200), tmp_path, seed=1, quick=True)
    assert set(res) == {"plain valves", "modbus (PLC restarted)", "opcua"}
    m, o = res["modbus (PLC restarted)"]["plc"], res["opcua"]["plc"]
    assert m["reconnects"] >= 1 and m["audit_ok"] and o["audit_ok"]
    if res["opcua"]["late_decisions"] == res["plain valves"]["late_decisions"] == 0:   # the sorter kept its timing
        assert o["failed_safe"] == 0
        assert {k: res["opcua"][k] for k in ("fragments", "shell_escapes", "meat_lost", "jets")} == \
               {k: res["plain valves"][k] for k in ("fragments", "shell_escapes", "meat_lost", "jets")}
    assert "Rejects through the PLC simulator" in buf.getvalue()


def test_plc_group_is_mounted():
    from foodvision.cli import main

    r = CliRunner().invoke(main, ["--help"])
    assert r.exit_code == 0 and "plc" in r.output
    r = CliRunner().invoke(main, ["plc", "simulate", "--help"])
    assert r.exit_code == 0 and "--protocol" in r.output
