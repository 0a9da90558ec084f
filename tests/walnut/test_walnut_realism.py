"""Acceptance of the synthetic walnut data, on the default set: brightness alone does not separate the classes.

On the default composition (table 5.1, 851 fragments) the histogram family must be
the worst, a texture family the best, and no family perfect (as in table 5.4).  A
few trials only: the full 100-trial numbers are in docs/walnut.md.
"""

import pytest

from foodvision.walnut.dataset import synthesize
from foodvision.walnut.protocol import ProtocolConfig, evaluate


@pytest.mark.slow
def test_histogram_worst_texture_best_none_perfect():
    ds = synthesize(0)
    assert len(ds) == 851
    r = evaluate(ds.features(n_jobs=2), ds.labels, config=ProtocolConfig(n_trials=3), seed=0, n_jobs=2)
    acc = {f: v["accuracy"]["mean"] for f, v in r["families"].items()}
    assert min(acc, key=acc.get) == "histogram"
    assert max(acc, key=acc.get) in ("lbp_var", "gabor", "cs_glcm", "wavelet")
    assert all(a < 1.0 for a in acc.values())
    assert r["svm_rfe"]["accuracy"]["mean"] > acc["histogram"]
