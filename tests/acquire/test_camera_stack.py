"""The camera side of a real line, against pylon's emulated GenICam camera (no mocks).

Configure through GenICam features validated against the device's limits, acquire frames
with block id and encoder count, detect a lost frame and reject its belt region, and run
the walnut twin through the camera with the same decisions as the same frames read directly.
"""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foodvision.acquire import CameraConfigError, CameraSettings, FrameCounter

EMU = "pylon://emulator"


def test_settings_validate_before_any_device():
    with pytest.raises(CameraConfigError, match="width"):
        CameraSettings(width=0, height=128)
    with pytest.raises(CameraConfigError, match="pixel_format.*Mono8, Mono12, Mono16.*'RGB8'"):
        CameraSettings(width=100, height=128, pixel_format="RGB8")
    with pytest.raises(CameraConfigError, match="exposure_us"):
        CameraSettings(width=100, height=128, exposure_us=float("nan"))


@given(st.lists(st.booleans(), min_size=1, max_size=60), st.integers(1, 512), st.integers(0, 10**6))
@settings(max_examples=60, deadline=None)
def test_frame_counter_places_every_delivered_frame_and_counts_every_lost_line(delivered, lines, count0):
    c = FrameCounter(lines, count0, block0=1)
    seen = []
    for k, ok in enumerate(delivered):
        if ok:
            first, _ = c.add(1 + k)
            seen.append((k, first))
    assert all(first == count0 + k * lines for k, first in seen)
    last = max((k for k, ok in enumerate(delivered) if ok), default=-1)
    lost_before_last = sum(1 for k in range(last + 1) if not delivered[k])
    assert c.lost_frames == lost_before_last
    assert sum(g.count1 - g.count0 + 1 for g in c.gaps) == lost_before_last * lines
    with pytest.raises(ValueError, match="out of order"):
        if last >= 0:
            c.add(1 + last)
        else:
            raise ValueError("out of order")


def test_list_info_and_limits_of_the_emulated_device():
    from foodvision.acquire.pylon import PylonCamera, list_cameras, parse_uri

    cams = list_cameras()
    assert any(c["device_class"] == "BaslerCamEmu" for c in cams)
    with pytest.raises(ValueError, match="pylon://"):
        parse_uri("gige://1.2.3.4")
    with PylonCamera(EMU) as cam:
        info = cam.info()
        assert info["features"]["Width"]["kind"] == "int" and "Mono12" in info["features"]["PixelFormat"]["symbols"]
        wmax = info["features"]["Width"]["max"]
        with pytest.raises(CameraConfigError, match=rf"Width: the device accepts 1\.\.{wmax}.*got {wmax + 1}"):
            cam.configure(CameraSettings(width=wmax + 1, height=64))
        with pytest.raises(CameraConfigError, match="TriggerSource: the device offers .*Software.*'Line9'"):
            cam.configure(CameraSettings(width=256, height=64, trigger_source="Line9"))
        with pytest.raises(CameraConfigError, match="ImageFilename"):
            cam.set_image_feed("/nonexistent-folder")


def test_configure_and_acquire_mono12_with_block_ids(tmp_path):
    from foodvision.acquire.pylon import PylonCamera
    from foodvision.acquire.source import CameraBlockSource

    with PylonCamera(EMU) as cam:
        cam.configure(CameraSettings(width=320, height=64, pixel_format="Mono12", exposure_us=100.0,
                                     trigger_source="Software"))
        assert cam.feature("Width")["value"] == 320 and cam.feature("PixelFormat")["value"] == "Mono12"
        cam.start()
        src = CameraBlockSource(cam, frames=5, software_trigger=True, count0=1000, first_block_id=0,
                                lose_frames={2})
        blocks = list(src)
        cam.stop()
    assert [b.tick0 for b in blocks] == [1000, 1064, 1192, 1256]        # the third frame was lost
    assert all(b.image.shape == (64, 320) and b.image.dtype == np.uint8 for b in blocks)
    s = src.summary()
    assert s["gaps"] == 1 and s["lost_frames"] == 1 and s["lost_lines"] == 64 and s["frames"] == 4
    assert src.counter.gaps[0].count0 == 1128 and src.counter.gaps[0].count1 == 1191


def _decisions(path):
    out = []
    for line in path.read_text().splitlines():
        r = json.loads(line)
        if "_audit" in r:              # the signed run markers (pid, times) differ from run to run
            continue
        for k in ("hash", "prev", "sig", "latency_ms"):
            r.pop(k, None)
        out.append(r)
    return out


def _run(model, tmp_path, name, camera, lose=(), acquisition="process"):
    from foodvision.io.audit import AuditLog
    from foodvision.sim.camera_feed import CameraFedLine
    from foodvision.sim.walnut_line import LineConfig, SimulatedLine
    from foodvision.sorter.simulate import simulate_sort

    cfg = LineConfig(belt_speed_m_s=0.5, arrival_rate_hz=80.0)
    seconds, seed = 0.8, 4
    path = tmp_path / f"{name}.jsonl"
    with AuditLog(path, fsync=False) as audit:
        if camera:
            with CameraFedLine(SimulatedLine(cfg, seed=seed), seconds, EMU, lose_frames=lose,
                               acquisition=acquisition) as line:
                s = simulate_sort(seconds, seed, model, audit=audit, line=line)
                s["camera"] = line.describe()["camera"]
        else:
            s = simulate_sort(seconds, seed, model, line_config=cfg, audit=audit)
    return s, path


@pytest.mark.parametrize("acquisition", ["process", "thread"])
def test_twin_through_the_camera_decides_as_the_same_frames_read_directly(model, tmp_path, acquisition):
    direct, pd = _run(model, tmp_path, "direct", camera=False)
    cam, pc = _run(model, tmp_path, "camera", camera=True, acquisition=acquisition)
    assert cam["camera"]["frames"] > 10 and cam["camera"]["gaps"] == 0
    assert cam["camera"].get("acquisition", "thread") == acquisition
    assert direct["late_decisions"] == cam["late_decisions"] == 0
    assert _decisions(pc) == _decisions(pd)
    for k in ("fragments", "shells", "shell_escapes", "meat_lost", "rejected", "jets"):
        assert cam[k] == direct[k], k


def test_a_lost_frame_is_detected_and_its_belt_region_rejected(model, tmp_path):
    s, path = _run(model, tmp_path, "gap", camera=True, lose={6})
    assert s["camera"]["gaps"] == 1 and s["camera"]["lost_lines"] == 128
    recs = [json.loads(x) for x in path.read_text().splitlines()]
    regions = [r for r in recs if r.get("type") == "region_reject"]
    lost = (6 * 128, 7 * 128 - 1)
    assert any(r["reason"].startswith("tick_gap") and r["tick0"] <= lost[0] and r["tick1"] >= lost[1]
               for r in regions), regions
    assert s["region_rejects"] >= 1


def test_cli_list_info_and_sort_from_a_camera(model, tmp_path):
    from click.testing import CliRunner

    from foodvision.acquire.cli import camera
    from foodvision.sorter.cli import sort

    res = CliRunner().invoke(camera, ["list", "--json"])
    assert res.exit_code == 0 and any(c["device_class"] == "BaslerCamEmu" for c in json.loads(res.output))
    res = CliRunner().invoke(camera, ["info", EMU, "--json"])
    assert res.exit_code == 0 and "Width" in json.loads(res.output)["features"]
    res = CliRunner().invoke(camera, ["info", "pylon://NO-SUCH-SERIAL"])
    assert res.exit_code == 2 and "not found" in res.output
    mp = tmp_path / "m.skops"
    model.save(mp)
    base = ["--model", str(mp), "--seconds", "0.3", "--json", "--out", str(tmp_path / "runs")]
    res = CliRunner().invoke(sort, [*base, "--camera", EMU, "--trigger-source", "Software"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output[res.output.index("{"):])
    assert s["source"]["frames"] == 12 and s["source"]["gaps"] == 0 and s["fragments"] == s["decisions_logged"]
    res = CliRunner().invoke(sort, [*base, "--simulate", "--camera", EMU, "--rate", "60"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output[res.output.index("{"):])
    assert s["camera"]["gaps"] == 0 and s["camera"]["frames"] >= 12 and "shell_escapes" in s
    res = CliRunner().invoke(sort, [*base, "--camera", "gige://10.0.0.1"])
    assert res.exit_code == 2 and "pylon://" in res.output
