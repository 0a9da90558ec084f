"""The poultry rig's twin recorded into a shift store (``foodvision record --simulate rig``).

The twin renders its run (:func:`foodvision.sim.twin.simulate_recording`: the calibration
pass, then ``fillets`` fillets), and the fillet pass is appended to a
:class:`foodvision.io.store.RigStoreWriter` tick block by tick block, as a line's acquisition
would: X-ray lines, the four CCDs' stripe profiles and the encoder count of every tick, one
durable chunk at a time.  The simulator's truth (``truth.json``, the schema of ``RIG.json``,
and ``fillets_truth.json``) is copied beside the arrays, so that ``foodvision rig inspect
STORE --rig STORE/truth.json`` scores the run; no pipeline reads it otherwise.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["record_rig_twin"]


def record_rig_twin(out: str | os.PathLike, *, fillets: int = 2, seed: int = 0, chunk_ticks: int = 512,
                    block: int = 256, progress: Any = None) -> dict[str, Any]:
    """Record ``fillets`` fillets of the rig's twin into the new store ``out``.

    Parameters
    ----------
    out : path-like
        New store folder (must not exist).
    fillets : int
        Fillets crossing the rig (>= 1).
    seed : int
        Seed of the twin (the same run as ``foodvision rig simulate --seed SEED --fillets K``).
    chunk_ticks : int
        Ticks per stored chunk.
    block : int
        Ticks appended at a time.
    progress : callable(done, total), optional
        Progress of the twin's rendering (:mod:`foodvision._progress`).

    Returns
    -------
    dict
        The store's :meth:`~foodvision.io.store.RigStore.describe`.
    """
    from foodvision.io.atomic import atomic_write_bytes
    from foodvision.io.store import RigStore, write_rig_store
    from foodvision.sim.twin import simulate_recording
    from foodvision.xray.source import open_fillet_pass

    out = Path(out)
    if out.exists():
        raise FileExistsError(f"store '{out}' exists: choose another --out (a store is never overwritten)")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"folder '{out.parent}' for store '{out.name}' does not exist")
    if isinstance(fillets, bool) or int(fillets) != fillets or fillets < 1:
        raise ValueError(f"fillets must be a positive integer, got {fillets!r}")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.twin-", dir=out.parent))
    try:
        rec = tmp / "rec"
        simulate_recording(rec, seed=int(seed), fillets=int(fillets), progress=progress)
        seg = open_fillet_pass(rec)
        write_rig_store(seg, out, chunk_ticks=chunk_ticks, block=block,
                        meta={"line": "poultry", "source": "simulated", "seed": int(seed), "fillets": int(fillets)})
        for name in ("truth.json", "fillets_truth.json"):     # the simulator's truth, for scoring only
            atomic_write_bytes(out / name, (rec / name).read_bytes())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return RigStore(out).describe()
