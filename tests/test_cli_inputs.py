"""Hostile inputs at the command line: every float option refuses NaN/inf, and a full disk
gives a message naming the path instead of a traceback."""

from __future__ import annotations

from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from diskfull import fill, run_cli, tiny_fs  # noqa: F401 (tiny_fs is a fixture)

from foodvision._cliparams import FiniteFloat
from foodvision.cli import main


def _walk(cmd: click.Command, ctx: click.Context, path: tuple[str, ...]):
    yield path, cmd
    if isinstance(cmd, click.Group):
        for name in cmd.list_commands(ctx):
            sub = cmd.get_command(ctx, name)
            yield from _walk(sub, click.Context(sub, parent=ctx, info_name=name), (*path, name))


def all_commands():
    ctx = click.Context(main, info_name="foodvision")
    return list(_walk(main, ctx, ()))


def test_every_float_option_is_finite():
    cmds = all_commands()
    assert len(cmds) > 30  # the whole tree was walked (groups are imported lazily)
    loose = []
    n_float = 0
    for path, cmd in cmds:
        for p in cmd.params:
            if isinstance(p.type, click.types.FloatParamType):
                n_float += 1
                if not isinstance(p.type, FiniteFloat):
                    loose.append(f"{' '.join(path)} {p.opts}")
    assert n_float > 40
    assert not loose, f"float options that accept NaN/inf: {loose}"


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN"])
def test_classify_threshold_nan_is_refused(tmp_path, value):
    model = tmp_path / "m.skops"
    model.write_bytes(b"x")  # never read: the option is refused at parse time
    img = tmp_path / "a.png"
    img.write_bytes(b"x")
    r = CliRunner().invoke(main, ["walnut", "classify", str(model), str(img), "--threshold", value])
    assert r.exit_code == 2, r.output
    assert "--threshold" in r.output and "not a finite number" in r.output


@pytest.mark.parametrize("args", [
    ["walnut", "sort", "--simulate", "--threshold", "nan"],
    ["walnut", "sort", "--simulate", "--threshold", "inf"],
    ["walnut", "sort", "--simulate", "--rate", "nan"],
    ["walnut", "synth", "--out", "X", "--min-size-mm", "nan"],
    ["rig", "inspect", ".", "--rig", "pyproject.toml", "--belt-speed", "inf"],
    ["calib", "tsai", "--cx", "nan"],
])
def test_float_options_refuse_nan(args):
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2, r.output
    assert "not a finite number" in r.output


def test_disk_full_synth_is_a_message(tiny_fs):
    r = run_cli("walnut", "synth", "--out", str(tiny_fs / "ds"), "--scale", "0.5", "--json")
    assert r.returncode == 1, r.stderr
    assert "disk full" in r.stderr and str(tiny_fs) in r.stderr
    assert "Traceback" not in r.stderr


def test_disk_full_calib_is_a_message(tiny_fs):
    data = Path(__file__).resolve().parent / "data" / "tsai-willson" / "cc_cd.dat"
    fill(tiny_fs)
    r = run_cli("calib", "tsai", str(data), "--ncx", "576", "--nfx", "576", "--dx", "0.023", "--dy", "0.023",
             "--cx", "258", "--cy", "204", "--out", str(tiny_fs / "cal.json"))
    assert r.returncode == 1, r.stderr
    assert "disk full" in r.stderr and "cal.json" in r.stderr and "Traceback" not in r.stderr


def test_disk_full_rig_simulate_is_a_message(tiny_fs):
    r = run_cli("rig", "simulate", "--out", str(tiny_fs / "REC"), "--fillets", "0", "--json")
    assert r.returncode == 1, r.stderr
    assert "disk full" in r.stderr and str(tiny_fs) in r.stderr and "Traceback" not in r.stderr


def test_disk_full_rig_inspect_is_a_message(tiny_fs, tmp_path):
    import numpy as np
    from threadpoolctl import threadpool_limits

    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.rig import default_rig
    from foodvision.sim.twin import RigTwin

    rig = default_rig()
    twin = RigTwin(rig, seed=3)
    rec = tmp_path / "REC"
    w = RecordingWriter(rec, rig.public(), None)
    with threadpool_limits(1):
        simulate_fillets(w, twin, 2, np.random.default_rng(5))
    w.write_json("truth.json", twin.truth())
    w.close()
    fill(tiny_fs)
    r = run_cli("rig", "inspect", str(rec), "--rig", str(rec / "truth.json"), "--out", str(tiny_fs / "o"), "--json",
             "--no-report")
    assert r.returncode != 0, r.stderr
    assert "disk full" in r.stderr and str(tiny_fs) in r.stderr and "Traceback" not in r.stderr


def test_binary_audit_file_is_a_message(tmp_path):
    p = tmp_path / "audit.jsonl"
    p.write_bytes(bytes(range(256)) * 4)
    r = CliRunner().invoke(main, ["audit", "verify", str(p)])
    assert r.exit_code == 1 and "not an audit log" in r.output and "line 1" in r.output
