"""The line configuration file: a complete example loads; every error names the key and the file line."""

import re
from pathlib import Path

import pytest

from foodvision.io.lineconfig import LineConfigError, load_line_config

DOC = Path(__file__).resolve().parents[2] / "docs" / "line-config.md"


def _example() -> str:
    return re.search(r"```toml\n(.*?)```", DOC.read_text(), re.S).group(1)


def test_the_documented_example_loads(tmp_path):
    p = tmp_path / "LINE.toml"
    p.write_text(_example())
    cfg = load_line_config(p)
    assert cfg.line.id == "walnut-1" and cfg.camera().width == 1500 and cfg.nozzles.count == 64
    s = cfg.camera("main").settings()
    assert s.height == 128 and s.trigger_source == "Line1" and s.extra == {"GainAuto": "Off"}
    with pytest.raises(LineConfigError, match="no camera with role 'xray'"):
        cfg.camera("xray")


@pytest.mark.parametrize("old,new,where,key", [
    ("width = 1500", "width = -3", "width = -3", "cameras.main.width"),
    ('pixel_format = "Mono8"', 'pixel_format = "RGB8"', 'pixel_format = "RGB8"', "cameras.main.pixel_format"),
    ("mm_per_count = 0.2", "mm_per_count = nan", "mm_per_count = nan", "encoder.mm_per_count"),
    ('uri = "opc.tcp://192.168.10.20:4840"', 'uri = "http://plc"', 'uri = "http://plc"', "plc.uri"),
    ("count = 64", "count = 64\ncuont = 3", "cuont = 3", "nozzles.cuont"),
])
def test_errors_name_the_key_and_the_line(tmp_path, old, new, where, key):
    text = _example().replace(old, new, 1)
    p = tmp_path / "LINE.toml"
    p.write_text(text)
    line = next(i + 1 for i, ln in enumerate(text.splitlines()) if ln.strip().startswith(where))
    with pytest.raises(LineConfigError) as e:
        load_line_config(p)
    assert f"{p}:{line}: {key}:" in str(e.value)


def test_syntax_errors_and_missing_files(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[line\nid = 1\n")
    with pytest.raises(LineConfigError, match="not valid TOML"):
        load_line_config(p)
    with pytest.raises(LineConfigError, match="cannot read"):
        load_line_config(tmp_path / "missing.toml")


def test_walnut_sort_takes_camera_and_geometry_from_the_line_file(model, tmp_path):
    import json

    from click.testing import CliRunner

    from foodvision.sorter.cli import sort

    text = _example().replace('uri = "pylon://21345678"', 'uri = "pylon://emulator"').replace(
        'trigger_source = "Line1"', 'trigger_source = "Software"').replace(
        'features = { "GainAuto" = "Off" }', "features = {}").replace(
        "line_rate_hz = 5000.0 ", "# no line rate on an area-scan emulator ").replace(
        'model = "/plant/models/walnut-2026-12.skops"', f'model = "{tmp_path / "m.skops"}"')
    p = tmp_path / "LINE.toml"
    p.write_text(text)
    model.save(tmp_path / "m.skops")
    res = CliRunner().invoke(sort, ["--line-config", str(p), "--seconds", "0.2", "--json", "--out",
                                    str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output[res.output.index("{"):])
    assert s["source"]["uri"] == "pylon://emulator" and s["source"]["frames"] == 8
    p.write_text(text.replace("exposure_us = 150.0", "exposure_us = 1e9"))
    res = CliRunner().invoke(sort, ["--line-config", str(p), "--seconds", "0.2", "--out", str(tmp_path / "runs")])
    assert res.exit_code == 2 and "ExposureTime" in res.output and "accepts" in res.output
    p.write_text(text.replace("width = 1500", "width = 0"))
    res = CliRunner().invoke(sort, ["--line-config", str(p), "--seconds", "0.2", "--out", str(tmp_path / "runs")])
    assert res.exit_code == 2 and "cameras.main.width" in res.output
