import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.sim.materials import MATERIALS, Spectrum, effective_mu, mu_linear, transmission
from foodvision.sim.poultry import CATEGORIES, KIND_SIZE_RANGES_MM, SIZE_RANGES_MM, make_fillet, make_layout


def test_mu_table_ordering_at_40kev():
    mu = {m: float(mu_linear(m, 40.0)) for m in MATERIALS}
    # physics sanity, not tuning: steel >> bone > glass/stone > plastic > meat
    assert mu["steel"] > 10 * mu["bone"]
    assert mu["bone"] > mu["stone"] > mu["plastic"] > mu["meat"] > 0
    # PET is 'close to meat': within 30 %
    assert mu["plastic"] / mu["meat"] < 1.3


def test_beam_hardening_effective_mu_falls_with_thickness():
    mu = effective_mu("meat", [1.0, 10.0, 30.0])
    assert np.all(np.diff(mu) < 0)
    assert (mu[0] - mu[-1]) / mu[0] > TOL["xray_beam_hardening_min_drop"]


@given(st.floats(0.0, 50.0), st.floats(0.0, 50.0))
@settings(max_examples=30, deadline=None)
def test_transmission_monotone_and_multiplicative_bound(a, b):
    # more material never transmits more; polychromatic T(a+b) >= T(a) T(b) (beam hardening)
    ta, tb, tab = (float(transmission({"meat": x})) for x in (a, b, a + b))
    assert tab <= min(ta, tb) + 1e-12
    assert tab >= ta * tb - 1e-12


def test_transmission_bad_input():
    with pytest.raises(ValueError, match="unknown material"):
        transmission({"unobtainium": 1.0})
    with pytest.raises(ValueError, match=">= 0"):
        transmission({"meat": -1.0})
    with pytest.raises(ValueError, match="energy_kev"):
        mu_linear("meat", 5.0)
    with pytest.raises(ValueError, match="kvp"):
        Spectrum(kvp=200.0)


def test_fillet_dimensions():
    rng = np.random.default_rng(0)
    for i in range(5):
        f = make_fillet(rng, i)
        assert 120 <= f.length <= 200 and 60 <= f.width <= 100 and 20 <= f.thickness <= 35
        assert f.grid.min() >= 0
        # smooth: no height jump of more than 2.5 mm between grid neighbours (0.5 mm apart) inside
        assert np.abs(np.diff(f.grid, axis=0)).max() < 2.5
        assert np.abs(np.diff(f.grid, axis=1)).max() < 2.5


def test_layout_contaminants_inside_meat_and_truth_json():
    rng = np.random.default_rng(3)
    lay = make_layout(rng, 6, contaminated_fraction=1.0)
    n = 0
    for f in lay.fillets:
        for c in f.contaminants:
            n += 1
            assert c.category in CATEGORIES
            lo, hi = KIND_SIZE_RANGES_MM.get(c.kind, SIZE_RANGES_MM[c.category])
            assert lo <= c.size_mm <= hi
            h = f.height(c.center[0], c.center[2])
            assert 0 < -c.center[1] < h  # centre below the surface, above the belt
    assert n > 0
    json.dumps(lay.truth())
    with pytest.raises(ValueError, match="n_fillets"):
        make_layout(rng, -1)
    with pytest.raises(ValueError, match="category_weights"):
        make_layout(rng, 1, category_weights={"wood": 1.0})
