"""Acquisition in a child process through a shared-memory ring, against pylon's emulated camera.

Real processes, real shared memory: frames and block ids cross the ring; a full ring loses
frames as block-id gaps (never silently); the child ends when its parent is killed, when it
is killed itself the reader's stream ends, and nothing (process, segment) is left behind.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from foodvision.acquire import CameraConfigError, CameraSettings
from foodvision.acquire.process import SHM_PREFIX, AcquisitionSpec, ProcessCamera
from foodvision.acquire.source import CameraBlockSource

EMU = "pylon://emulator"
SHM = Path("/dev/shm")


def _gone(pid: int) -> bool:
    """The process ended (a zombie waiting for its reaper counts as ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def _wait(cond, seconds: float = 30.0) -> bool:
    for _ in range(int(seconds / 0.05)):
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def _segments() -> set[str]:
    return {p.name for p in SHM.glob(SHM_PREFIX + "*")} if SHM.is_dir() else set()


def test_frames_cross_the_ring_with_block_ids_and_nothing_is_left_behind():
    before = _segments()
    spec = AcquisitionSpec(EMU, CameraSettings(width=320, height=64, pixel_format="Mono12", exposure_us=100.0,
                                               trigger_source="Software"), frames=12, software_trigger=True,
                           wait_for_reader=True)
    with ProcessCamera(spec, slots=4) as cam:
        pid, name = cam.pid, cam.shm_name
        assert not _gone(pid) and name in _segments()
        assert cam.device["device_class"] == "BaslerCamEmu"
        src = CameraBlockSource(cam, count0=500, first_block_id=0, lose_frames={3})
        blocks = list(src)
    assert [b.tick0 for b in blocks][:4] == [500, 564, 628, 756]       # the fourth frame was lost
    assert len(blocks) == 11 and all(b.image.shape == (64, 320) and b.image.dtype == np.uint8 for b in blocks)
    s = src.summary()
    assert s["acquisition"] == "process" and s["ring_overflows"] == 0
    assert s["gaps"] == 1 and s["lost_frames"] == 1 and s["frames"] == 11
    assert cam.exitcode == 0 and _gone(pid)
    assert _segments() == before


def test_the_same_pixels_as_the_camera_grabbed_in_this_process(tmp_path):
    import tifffile

    from foodvision.acquire.pylon import PylonCamera

    rng = np.random.default_rng(1)
    for k in range(4):
        tifffile.imwrite(tmp_path / f"f-{k}.tiff", rng.integers(0, 256, (32, 96), dtype=np.uint8))
    settings = CameraSettings(width=96, height=32, trigger_source="Software")
    spec = AcquisitionSpec(EMU, settings, frames=4, software_trigger=True, image_feed=str(tmp_path),
                           wait_for_reader=True)
    with ProcessCamera(spec) as cam:
        remote = [b.image for b in CameraBlockSource(cam, first_block_id=0)]
    with PylonCamera(EMU) as cam:
        cam.configure(settings)
        cam.set_image_feed(tmp_path)
        cam.start()
        local = [b.image for b in CameraBlockSource(cam, frames=4, software_trigger=True)]
        cam.stop()
    assert len(remote) == len(local) == 4
    assert all(np.array_equal(a, b) for a, b in zip(remote, local))


def test_a_full_ring_loses_frames_as_gaps_never_silently():
    spec = AcquisitionSpec(EMU, CameraSettings(width=128, height=16, trigger_source="Software"), frames=40,
                           software_trigger=True)
    with ProcessCamera(spec, slots=2) as cam:
        src = CameraBlockSource(cam, first_block_id=0)
        blocks = []
        for b in src:                      # a reader slower than the camera
            blocks.append(b)
            time.sleep(0.02)
    s = src.summary()
    assert s["ring_overflows"] > 0
    # every frame the child acquired is either delivered or counted lost, lost ones as gaps
    assert s["frames"] + s["lost_frames"] == 40 and s["lost_frames"] == s["ring_overflows"]
    ticks = [b.tick0 for b in blocks]
    assert ticks == sorted(ticks) and all(t % 16 == 0 for t in ticks)
    assert sum(g.count1 - g.count0 + 1 for g in src.counter.gaps) == 16 * s["lost_frames"]


def test_a_configuration_error_in_the_child_names_the_feature_and_leaves_nothing():
    before = _segments()
    spec = AcquisitionSpec(EMU, CameraSettings(width=256, height=64, trigger_source="Line9"), frames=2)
    cam = ProcessCamera(spec)
    with pytest.raises(CameraConfigError, match="TriggerSource: the device offers .*'Line9'"):
        cam.open()
    assert cam.exitcode is not None and _segments() == before


def test_a_killed_child_ends_the_stream_and_close_cleans_up():
    before = _segments()
    spec = AcquisitionSpec(EMU, CameraSettings(width=128, height=16, trigger_source="Software"),
                           software_trigger=True, wait_for_reader=True)          # open-ended
    cam = ProcessCamera(spec, slots=4).open()
    try:
        src = CameraBlockSource(cam, first_block_id=0, timeout_ms=500)
        it = iter(src)
        first = [next(it) for _ in range(3)]
        os.kill(cam.pid, signal.SIGKILL)
        rest = list(it)                    # ends: the doorbell pipe closed
        assert len(first) == 3 and len(rest) <= 4
    finally:
        cam.close()
    assert cam.exitcode == -signal.SIGKILL and _segments() == before


def test_the_child_ends_when_its_parent_is_killed(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time
        from foodvision.acquire import CameraSettings
        from foodvision.acquire.process import AcquisitionSpec, ProcessCamera
        spec = AcquisitionSpec({EMU!r}, CameraSettings(width=128, height=16, trigger_source="Software"),
                               software_trigger=True)
        cam = ProcessCamera(spec).open()
        print(cam.pid, cam.shm_name, flush=True)
        time.sleep(600)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env)
    try:
        pid, name = parent.stdout.readline().split()
        pid = int(pid)
        assert not _gone(pid) and name in _segments()
        parent.send_signal(signal.SIGKILL)
        parent.wait(30)
        assert _wait(lambda: _gone(pid)), "the acquisition child outlived its parent"
        assert _wait(lambda: name not in _segments()), "the ring's shared memory outlived both processes"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(30)


def test_the_child_ends_by_itself_when_no_frame_comes():
    before = _segments()
    # frame-start trigger on an input nothing drives: every grab times out
    spec = AcquisitionSpec(EMU, CameraSettings(width=128, height=16, trigger_source="Line1"), timeout_ms=200,
                           max_timeouts=2)
    with ProcessCamera(spec) as cam:
        pid = cam.pid
        src = CameraBlockSource(cam, timeout_ms=5000)
        assert list(src) == []
        assert cam.ended and _wait(lambda: _gone(pid))
        assert src.summary()["failed_grabs"] >= 2
    assert cam.exitcode == 0 and _segments() == before
