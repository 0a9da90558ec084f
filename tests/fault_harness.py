"""Fault and forgery helpers: a ``foodvision`` command in a real process whose audit writer kills (SIGKILL,
by its own pid) or pauses itself right after its first decision record is written; a forged model file."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SRC = str(Path(__file__).resolve().parents[1] / "src")

# runs `foodvision ARGS` with the audit log's writer patched to act after its first reject record is written:
# "kill" sends SIGKILL to its own pid; "pause" waits (bounded) until the file named by $FV_GO exists
_PATCHED = """
import os, signal, sys, time
from foodvision.io import audit as A
orig = A.AuditLog.extend
def extend(self, recs):
    h = orig(self, recs)
    if any(r.get("event") == "reject" or r.get("type") == "decision" for r in recs):
        if os.environ["FV_ACT"] == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        open(os.environ["FV_READY"], "w").close()
        for _ in range(1200):
            if os.path.exists(os.environ["FV_GO"]):
                break
            time.sleep(0.1)
        A.AuditLog.extend = orig
    return h
A.AuditLog.extend = extend
from foodvision.cli import main
main(sys.argv[1:], prog_name="foodvision")
"""


def patched_run(args, act, tmp_path):
    """Start ``foodvision ARGS`` in a real process whose audit writer kills or pauses itself after the
    first decision record (see _PATCHED); return the process and the (ready, go) flag files."""
    ready, go = tmp_path / f"ready-{act}", tmp_path / f"go-{act}"
    env = {**os.environ, "PYTHONPATH": SRC, "FV_ACT": act, "FV_READY": str(ready), "FV_GO": str(go)}
    proc = subprocess.Popen([sys.executable, "-c", _PATCHED, *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, ready, go


def wait_for(path, proc, timeout=600):
    for _ in range(int(timeout / 0.1)):
        if Path(path).exists():
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    raise AssertionError(f"{path} did not appear")


def forge_model(model_path, dest):
    """Invert the model's decision and recompute its content hash, keeping the original signature."""
    import skops.io as sio

    from foodvision.walnut.model import TRUSTED_TYPES, WalnutModel

    state = sio.loads(Path(model_path).read_bytes(), trusted=TRUSTED_TYPES)
    m = WalnutModel.load(model_path)
    for name in ("dual_coef_", "_dual_coef_", "intercept_", "_intercept_"):
        setattr(m.svc, name, -np.asarray(getattr(m.svc, name)))
    m._sha = None
    forged = {**m._state(), "signature": state["signature"], "signer_public_key": state["signer_public_key"]}
    assert forged["sha256"] != state["sha256"]
    Path(dest).write_bytes(sio.dumps(forged))
    return dest
