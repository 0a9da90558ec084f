"""A recorded fillet pass of the default rig's twin, shared by the suites that inspect one."""

from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits


def record_fillet_pass(folder: Path, fillets: int, *, contaminated_fraction: float | None = None) -> Path:
    """Record ``fillets`` fillets of ``RigTwin(default_rig(), seed=3)`` (layout rng seed 5) into
    ``folder / "REC"`` with the twin's ``truth.json``; return the recording's folder.

    ``contaminated_fraction`` (optional) is passed to the layout.
    """
    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.rig import default_rig
    from foodvision.sim.twin import RigTwin

    rig = default_rig()
    twin = RigTwin(rig, seed=3)
    rec = Path(folder) / "REC"
    w = RecordingWriter(rec, rig.public(), None)
    kw = {} if contaminated_fraction is None else {"layout_kwargs": {"contaminated_fraction": contaminated_fraction}}
    with threadpool_limits(1):
        simulate_fillets(w, twin, int(fillets), np.random.default_rng(5), **kw)
    w.write_json("truth.json", twin.truth())
    w.close()
    return rec
