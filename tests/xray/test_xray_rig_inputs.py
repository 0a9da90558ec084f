"""``rig inspect`` with a rig file or a recording that does not fit: refused before any output, with the reason."""

import copy
import json

import pytest
from click.testing import CliRunner
from cliout import json_of
from fillet_pass import record_fillet_pass

from foodvision.cli import main
from foodvision.xray.rigcheck import BELT_HEIGHT_RMS_MM, RigMismatchError, check_rig_fits
from foodvision.xray.source import open_fillet_pass


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Three fillets of the twin (two contaminated) and the rig file (truth.json, the RIG.json schema)."""
    rec = record_fillet_pass(tmp_path_factory.mktemp("poultry"), 3, contaminated_fraction=0.67)
    return rec, json.loads((rec / "truth.json").read_text())


def _swap(rig, a, b):
    r = copy.deepcopy(rig)
    r["ccd"][a], r["ccd"][b] = r["ccd"][b], r["ccd"][a]
    return r


def test_the_right_rig_fits(recording):
    rec, rig = recording
    rep = check_rig_fits(open_fillet_pass(rec), rig)
    assert rep["ok"] and rep["empty_ticks"] >= 20
    for c in ("A1", "A2", "B1", "B2"):
        assert rep["cameras"][c]["belt_height_rms_mm"] < BELT_HEIGHT_RMS_MM / 10


@pytest.mark.parametrize("a, b", [("A1", "B1"), ("A1", "A2"), ("B1", "B2")])
def test_swapped_cameras_are_refused(recording, a, b):
    rec, rig = recording
    with pytest.raises(RigMismatchError, match=rf"camera {a}: its stripe on empty belt lies .* mm RMS off") as ei:
        check_rig_fits(open_fillet_pass(rec), _swap(rig, a, b))
    assert f"camera {b}:" in str(ei.value) and "--no-rig-check" in str(ei.value)


def test_a_camera_of_another_rig_is_refused(recording):
    """A1 mounted 10 mm higher (another rig, or a camera bumped after calibration)."""
    rec, rig = recording
    r = copy.deepcopy(rig)
    r["ccd"]["A1"]["T"][1] += 10.0
    with pytest.raises(RigMismatchError, match=r"camera A1: its stripe"):
        check_rig_fits(open_fillet_pass(rec), r)


@pytest.mark.parametrize("key, value, match", [
    ("dx", 0.0099, r"camera B2: sensor dx is 0.0099 in the rig file, 0.0074 in the recording"),
    ("width", 1280, r"camera B2: the recording's stripe profiles have 640 columns, the rig's sensor 1280"),
])
def test_another_sensor_is_refused(recording, key, value, match):
    rec, rig = recording
    r = copy.deepcopy(rig)
    r["ccd"]["B2"][key] = value
    with pytest.raises(RigMismatchError, match=match):
        check_rig_fits(open_fillet_pass(rec), r)


def test_a_missing_camera_is_refused(recording):
    rec, rig = recording
    r = copy.deepcopy(rig)
    del r["ccd"]["A2"]
    with pytest.raises(RigMismatchError, match=r"camera A2 of the recording is not in the rig file"):
        check_rig_fits(open_fillet_pass(rec), r)


def test_cli_refuses_a_swapped_rig_before_any_output_and_can_be_overridden(recording, tmp_path):
    rec, rig = recording
    bad = tmp_path / "RIG.json"
    bad.write_text(json.dumps(_swap(rig, "A1", "B1")))
    out = tmp_path / "o"
    r = CliRunner().invoke(main, ["rig", "inspect", str(rec), "--rig", str(bad), "--out", str(out), "--json",
                                  "--no-report"])
    assert r.exit_code == 2 and "does not fit the recording" in r.output and "--no-rig-check" in r.output
    assert not out.exists()
    r = CliRunner().invoke(main, ["rig", "inspect", str(rec), "--rig", str(bad), "--out", str(out), "--json",
                                  "--no-report", "--no-rig-check"])
    assert r.exit_code == 0, r.output
    s = json_of(r)
    assert s["rig_check"]["ok"] is None and "skipped" in s["rig_check"]["note"]


@pytest.mark.parametrize("content, match", [
    ("5", r"must hold a JSON object .* got a int"),
    ("[1, 2]", r"must hold a JSON object"),
    (None, r"ccd.A1.f must be a finite number, got '10.05'"),
    ("{\"ccd\": 3, \"xray\": {}}", r"'ccd' must map camera names"),
])
def test_damaged_rig_files_are_messages(recording, tmp_path, content, match):
    rec, rig = recording
    p = tmp_path / "RIG.json"
    if content is None:
        r = copy.deepcopy(rig)
        r["ccd"]["A1"]["f"] = "10.05"
        content = json.dumps(r)
    p.write_text(content)
    r = CliRunner().invoke(main, ["rig", "inspect", str(rec), "--rig", str(p), "--out", str(tmp_path / "o"),
                                  "--no-report"])
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    import re

    assert re.search(match, " ".join(r.output.split())), r.output


def test_inspect_dot_and_stale_crops(recording, tmp_path, monkeypatch):
    """``rig inspect .`` inside the recording names the output after the folder; a second run with fewer
    products into the same --out (with --force) leaves exactly its own crops, the earlier ones moved aside."""
    import shutil

    rec, rig = recording
    mine = tmp_path / "REC"
    shutil.copytree(rec, mine)
    monkeypatch.chdir(mine)
    r = CliRunner().invoke(main, ["rig", "inspect", ".", "--rig", "truth.json", "--json", "--no-report"])
    assert r.exit_code == 0, r.output
    out = tmp_path / "REC-inspection"
    s = json_of(r)
    assert s["output"] == str(out) and s["products"] == 3
    crops = sorted(p.name for p in (out / "crops").iterdir())
    assert len(crops) == 3
    (out / "crops" / "product_00007.npz").write_bytes(b"an earlier run's crop")
    r = CliRunner().invoke(main, ["rig", "inspect", ".", "--rig", "truth.json", "--json", "--no-report", "--force"])
    assert r.exit_code == 0, r.output
    s = json_of(r)
    assert sorted(p.name for p in (out / "crops").iterdir()) == crops
    moved = s["stale_crops_moved"]
    assert moved["n"] == 1 and (tmp_path / "REC-inspection" / "crops-replaced").is_dir()
    assert [p.name for p in (out / "crops-replaced").rglob("*.npz")] == ["product_00007.npz"]


def _copy_with_manifest(rec, tmp_path, edit=None):
    import shutil

    mine = tmp_path / "REC"
    shutil.copytree(rec, mine)
    if edit is not None:
        m = json.loads((mine / "manifest.json").read_text())
        edit(m["segments"][-1])
        (mine / "manifest.json").write_text(json.dumps(m))
    return mine


@pytest.mark.parametrize("rel, why", [("/dev/zero", "absolute path"), ("../../../../../etc/passwd", "outside")])
def test_profile_paths_stay_inside_the_recording(recording, tmp_path, rel, why):
    from foodvision.io.recording import RecordingFormatError

    rec, _ = recording
    mine = _copy_with_manifest(rec, tmp_path, lambda s: s["profiles"]["A1"].update(row=rel))
    with pytest.raises(RecordingFormatError, match=why):
        open_fillet_pass(mine).profiles()


def test_truncated_reference_line_names_the_file(recording, tmp_path):
    from foodvision.io.recording import RecordingFormatError

    rec, _ = recording
    mine = _copy_with_manifest(rec, tmp_path)
    f = mine / "fillets" / "xray_dark.tif"
    f.write_bytes(f.read_bytes()[:100])
    with pytest.raises(RecordingFormatError, match=r"file 'fillets/xray_dark.tif' is corrupt or truncated"):
        open_fillet_pass(mine).xray_references()
