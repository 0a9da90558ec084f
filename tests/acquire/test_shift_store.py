"""Shift stores survive a killed writer and a full disk, and replay complete or not."""

import json
import os
import subprocess
import textwrap

import numpy as np
import pytest
from click.testing import CliRunner
from procs import kill_when_ready

from foodvision.io.store import ShiftStore, ShiftStoreWriter, StoreError


def _lines(lo, n, width):
    i = np.arange(lo, lo + n)[:, None]
    return ((i * 7 + np.arange(width)[None, :]) % 251).astype(np.uint8)


def test_round_trip_partial_chunk_and_tick_gaps(tmp_path):
    p = tmp_path / "s"
    with ShiftStoreWriter(p, 40, chunk_lines=16, meta={"line_rate_hz": 1000.0}) as w:
        w.append(_lines(0, 30, 40), np.arange(30))
        w.append(_lines(30, 10, 40), np.arange(100, 110))      # a gap of 70 counts
        assert ShiftStore(p).lines == 32 and not ShiftStore(p).complete   # readable while written
    s = ShiftStore(p)
    assert s.complete and s.lines == 40 and s.describe()["chunks"] == 3
    img, tk = s.read()
    assert np.array_equal(img, np.r_[_lines(0, 30, 40), _lines(30, 10, 40)])
    blocks = list(s.blocks(16))
    assert [(b.tick0, b.n_lines) for b in blocks] == [(0, 16), (16, 14), (100, 2), (102, 8)]
    with pytest.raises(FileExistsError, match="never overwritten"):
        ShiftStoreWriter(p, 40)
    with pytest.raises(StoreError, match=r"shape \(n, 40\)"):
        ShiftStoreWriter(tmp_path / "t", 40).append(np.zeros((3, 41), np.uint8), np.arange(3))
    with pytest.raises(StoreError, match="not a shift store"):
        ShiftStore(tmp_path)


_WRITER = textwrap.dedent("""
    import sys, time, numpy as np
    from foodvision.io.store import ShiftStoreWriter
    w = ShiftStoreWriter(sys.argv[1], 64, chunk_lines=32)
    k = 0
    while True:
        i = np.arange(k, k + 8)[:, None]
        w.append(((i * 7 + np.arange(64)[None, :]) % 251).astype(np.uint8), np.arange(k, k + 8))
        k += 8
        time.sleep(0.002)
""")


def test_a_writer_killed_with_sigkill_loses_at_most_its_last_chunk(tmp_path):
    p = tmp_path / "killed"
    script = tmp_path / "writer.py"
    script.write_text(_WRITER)
    kill_when_ready([script, p], lambda: ShiftStore(p).lines >= 5 * 32)
    s = ShiftStore(p)
    assert not s.complete and s.lines >= 160 and s.lines % 32 == 0
    img, tk = s.read()
    assert np.array_equal(img, _lines(0, s.lines, 64)) and np.array_equal(tk, np.arange(s.lines))
    res = CliRunner().invoke(__import__("foodvision.acquire.cli", fromlist=["record"]).record,
                             ["info", str(p), "--json"])
    d = json.loads(res.output)
    assert d["complete"] is False and d["lines"] == s.lines and "zarr v3" in d["format"]


def test_a_full_disk_keeps_every_committed_chunk(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        if os.environ.get("CI"):
            pytest.fail("CI runs as root: a tmpfs must mount for this test")
        pytest.skip("mounting a tmpfs needs root")
    try:
        w = ShiftStoreWriter(mnt / "s", 500, chunk_lines=64)
        rng = np.random.default_rng(0)
        written = 0
        with pytest.raises(OSError):
            for _ in range(100000):
                w.append(rng.integers(0, 255, (64, 500), dtype=np.uint8), np.arange(written, written + 64))
                written += 64
        s = ShiftStore(mnt / "s")
        assert not s.complete and 0 < s.lines <= written and s.lines % 64 == 0
        s.read()          # every committed chunk is readable
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_record_the_twin_and_replay_it_with_the_sorter(model, tmp_path):
    from foodvision.acquire.cli import record
    from foodvision.sorter.cli import sort

    st = tmp_path / "shift"
    res = CliRunner().invoke(record, ["--simulate", "walnut", "--out", str(st), "--seconds", "0.5", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["lines"] == 2560 and d["complete"] and d["meta"]["line_rate_hz"] == 5000.0
    res = CliRunner().invoke(record, ["--simulate", "walnut", "--out", str(st)])
    assert res.exit_code != 0 and "never overwritten" in res.output
    mp = tmp_path / "m.skops"
    model.save(mp)
    res = CliRunner().invoke(sort, ["--recording", str(st), "--model", str(mp), "--json", "--out",
                                    str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output[res.output.index("{"):])
    assert s["fragments"] > 20 and s["decisions_logged"] == s["fragments"] and s["source"]["lines"] == 2560
    res = CliRunner().invoke(sort, ["--recording", str(st), "--simulate", "--model", str(mp)])
    assert res.exit_code != 0 and "--recording" in res.output


def test_record_an_emulated_camera_into_a_store(tmp_path):
    from foodvision.acquire.cli import record

    out = tmp_path / "cam-shift"
    res = CliRunner().invoke(record, ["--camera", "pylon://emulator", "--trigger-source", "Software",
                                      "--seconds", "0.2", "--lines-per-frame", "128", "--chunk-lines", "256",
                                      "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output[res.output.index("{"):])
    s = ShiftStore(out)
    assert d["complete"] and d["lines"] == s.lines > 0 and s.lines % 128 == 0
    assert d["meta"]["device"]["device_class"] == "BaslerCamEmu"
    _, ticks = s.read()
    assert np.array_equal(ticks, np.arange(s.lines))          # no frame lost
    res = CliRunner().invoke(record, ["--camera", "pylon://emulator", "--trigger-source", "Line9",
                                      "--out", str(tmp_path / "bad")])
    assert res.exit_code == 2 and "TriggerSource" in res.output
