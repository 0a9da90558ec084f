"""A real full disk for the tests: a 1 MiB tmpfs, filled on demand, and the CLI run as a process on it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


@pytest.fixture
def tiny_fs(tmp_path):
    """A 1 MiB tmpfs (a real full disk); skipped, with the reason, when this process may not mount one."""
    d = tmp_path / "tiny"
    d.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command: cannot make a small file system")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"mounting a 1 MiB tmpfs was refused ({r.stderr.strip()}): needs root or CAP_SYS_ADMIN")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)


def fill(fs: Path) -> None:
    """Fill the file system: the next write of any size fails with ENOSPC."""
    with open(fs / "filler", "wb") as fh:
        try:
            while True:
                fh.write(b"\0" * 65536)
                fh.flush()
        except OSError:
            pass


def run_cli(*args, cwd=None) -> subprocess.CompletedProcess:
    """``python -m foodvision ARGS`` in a fresh process (this checkout's package), bounded to 10 minutes."""
    env = dict(os.environ, PYTHONPATH=str(SRC))
    return subprocess.run([sys.executable, "-m", "foodvision", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=600)
