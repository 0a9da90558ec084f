"""What failed or killed writers leave behind: removed or reused on the next run, never blocking it
(real processes, kill -9 by pid); file permissions of results."""

import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

from click.testing import CliRunner
from cliout import json_of

from foodvision.cli import main
from foodvision.io.atomic import atomic_write_json, default_file_mode

SRC = str(Path(__file__).resolve().parents[2] / "src")


def _python(code, *args):
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)], env={**os.environ, "PYTHONPATH": SRC},
                            stdout=subprocess.PIPE, text=True)


def test_partial_recording_of_a_killed_writer_is_removed_on_the_next_run(tmp_path, caplog):
    from foodvision.io.recording import RecordingWriter

    rec = tmp_path / "REC"
    proc = _python("import sys, time\nfrom foodvision.io.recording import RecordingWriter\n"
                   "w = RecordingWriter(sys.argv[1], {}, None)\nprint(w.tmp, flush=True)\ntime.sleep(120)\n", rec)
    partial = Path(proc.stdout.readline().strip())
    assert partial.is_dir() and partial.name.endswith(".partial")
    live = RecordingWriter(rec, {}, None)             # the writer is alive: its folder is left alone
    assert partial.is_dir() and live.removed_stale == []
    live.abort()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with caplog.at_level("WARNING"):
        w = RecordingWriter(rec, {}, None)
    assert w.removed_stale == [partial] and not partial.exists()
    assert any(f"pid {proc.pid}" in r.getMessage() for r in caplog.records)
    w.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["REC"]
    assert stat.S_IMODE(os.stat(rec).st_mode) == 0o777 & ~(0o666 & ~default_file_mode())


def test_writer_failing_on_a_full_disk_leaves_no_partial_folder(tmp_path):
    import numpy as np

    from foodvision.io.recording import RecordingWriter

    w = RecordingWriter(tmp_path / "REC", {}, None)
    seg = w.segment("calibration", cameras={"A1": (4, 6)}, n_pixels=4)
    seg.add_tick(np.zeros(4, np.uint16), {"A1": np.zeros((4, 6), np.uint8)})

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    seg._tw["A1"].close = full            # the TIFF writer's last flush meets a full disk, in abort too
    try:
        with w:
            full()
    except OSError:
        pass
    assert list(tmp_path.iterdir()) == []


_KILL_SYNTH = """
import os, signal, sys
from foodvision.io import atomic
orig, n = atomic.atomic_write_bytes, [0]
def write(path, data, **kw):
    n[0] += 1
    if n[0] > 5:
        os.kill(os.getpid(), signal.SIGKILL)
    return orig(path, data, **kw)
import foodvision.walnut.dataset as d
d.atomic_write_bytes = write
from foodvision.cli import main
main(sys.argv[1:])
"""


def test_partial_synth_folder_does_not_block_its_rerun(tmp_path):
    out = tmp_path / "ds"
    args = ["walnut", "synth", "--out", out, "--seed", "2", "--scale", "0.05", "--json"]
    proc = _python(_KILL_SYNTH, *args)
    proc.communicate(timeout=600)
    assert proc.returncode == -9 and len(list((out / "images").iterdir())) == 5
    assert not (out / "labels.csv").exists()
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    assert json_of(r)["n_images"] == 43
    assert not (out / "labels.csv.lock").exists()
    # a complete dataset still needs --force; so does a folder of other files
    assert CliRunner().invoke(main, [str(a) for a in args]).exit_code != 0
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    r = CliRunner().invoke(main, ["walnut", "synth", "--out", str(other), "--scale", "0.05"])
    assert r.exit_code != 0 and (other / "notes.txt").read_text() == "mine"


def test_results_get_the_mode_of_ordinary_files(tmp_path):
    p = atomic_write_json(tmp_path / "r.json", {"a": 1})
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert stat.S_IMODE(os.stat(p).st_mode) == stat.S_IMODE(os.stat(plain).st_mode) == default_file_mode()
