"""Shared fixtures of the X-ray inspection tests: a small simulated fillet pass (session-scoped)."""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(scope="session")
def rig():
    from foodvision.sim.rig import default_rig

    return default_rig()


@pytest.fixture(scope="session")
def mapper(rig):
    from foodvision.xray.range import RangeMapper, load_rig_luts

    luts, info = load_rig_luts(rig.truth())
    return RangeMapper(luts, info["n_pixels"])


@pytest.fixture(scope="session")
def small_pass(rig):
    """Three fillets: the first clean, the second with a 3 mm calcified bone and a 2 mm steel ball, the third clean."""
    from foodvision.sim.poultry import _random_contaminant, iter_fillet_pass, make_layout

    with threadpool_limits(1):
        rng = np.random.default_rng(11)
        lay = make_layout(rng, 3, belt_x_range=tuple(rig.belt_x_range), contaminated_fraction=0.0,
                          product_mix="simple")
        f = lay.fillets[1]
        for cat, size in (("bone", 3.0), ("metal", 2.0)):
            for _ in range(50):
                c = _random_contaminant(rng, f, cat, size)
                if c is not None and (cat != "bone" or c.kind == "bone_calcified"):
                    f.contaminants.append(c)
                    break
        assert len(f.contaminants) == 2
        blocks = list(iter_fillet_pass(lay, rig, seed=7, block=256))
    return lay, blocks
