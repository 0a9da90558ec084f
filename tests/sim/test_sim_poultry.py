"""The poultry twin: its public names, its ray-path geometry, and the recorded fillet pass."""

import ast
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

import foodvision.sim.poultry as poultry
from foodvision.io import recording
from foodvision.io.recording import ROW_MISSING, ROW_SCALE, Recording, RecordingWriter, decode_rows, encode_rows
from foodvision.sim.poultry import (
    Contaminant,
    Fillet,
    FilletLayout,
    StripeCamera,
    StripeOptics,
    iter_fillet_pass,
    make_layout,
    place_contaminant,
    render_stripe_rows,
    render_xray_lines,
    simulate_fillets,
    stripe_cameras,
)
from foodvision.sim.rig import default_rig
from foodvision.sim.twin import RigTwin, simulate_recording

PACKAGE = Path(poultry.__file__).parent


def test_every_public_name_is_importable_from_the_package():
    for name in poultry.__all__:
        assert getattr(poultry, name) is not None, name
    # the stripe-row codec is the recording format's, one object under every old name
    import foodvision.xray.source as source

    assert poultry.encode_rows is recording.encode_rows
    assert (poultry.ROW_SCALE, poultry.ROW_MISSING) == (source.ROW_SCALE, source.ROW_MISSING) == (64, 65535)
    assert source.decode_rows is recording.decode_rows


def test_every_kernel_is_compiled_with_the_on_disk_cache():
    tree = ast.parse((PACKAGE / "_kernels.py").read_text())
    jitted = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            for d in node.decorator_list:
                if isinstance(d, ast.Call) and ast.unparse(d.func) == "numba.njit":
                    jitted.append(node.name)
                    assert {k.arg: ast.literal_eval(k.value) for k in d.keywords}.get("cache") is True, node.name
    assert len(jitted) == 8


@settings(max_examples=60, deadline=None)
@given(row=st.floats(0.0, (ROW_MISSING - 2) / ROW_SCALE))
def test_stored_rows_decode_within_half_a_code_step(row):
    code = encode_rows(np.array([row]))
    assert code.dtype == np.uint16 and code[0] != ROW_MISSING
    assert abs(decode_rows(code)[0] - row) <= 0.5 / ROW_SCALE


def test_rows_without_stripe_are_stored_as_missing():
    code = encode_rows(np.array([[np.nan, -0.5], [np.inf, (ROW_MISSING - 1) / ROW_SCALE]]))
    assert (code == ROW_MISSING).all()
    assert np.isnan(decode_rows(code)).all()


def _slab(thickness=10.0, contaminants=()):
    """A flat 200 x 200 mm slab of meat centred on the beam at tick 0."""
    grid = np.full((401, 401), thickness)
    f = Fillet(index=0, grid=grid, u0=-100.0, v0=-100.0, center_xz=(0.0, 0.0), yaw=0.0, length=200.0, width=200.0,
               thickness=thickness, contaminants=list(contaminants))
    return FilletLayout(fillets=[f], pitch_mm=0.4, n_ticks=10)


@settings(max_examples=30, deadline=None)
@given(angle=st.floats(-0.12, 0.12), h=st.floats(2.0, 40.0))
def test_meat_path_through_a_flat_slab_is_thickness_over_cosine(angle, h):
    d = np.array([[math.sin(angle), math.cos(angle)]])
    paths = _slab(h).xray_path_lengths([0.0], (0.0, -700.0), d)
    assert set(paths) == {"meat"}
    assert abs(paths["meat"][0, 0] - h / math.cos(angle)) < TOL["rig_exact"]


@pytest.mark.parametrize("offset", [0.0, 1.0, 1.9])
def test_a_contaminant_replaces_its_chord_of_meat(offset):
    r = 2.0
    c = Contaminant(category="metal", material="steel", fraction=1.0, size_mm=2 * r, center=[offset, -5.0, 0.0],
                    axes=[r, r, r], rotation=np.eye(3).tolist(), fillet=0)
    d = np.array([[0.0, 1.0]])
    paths = _slab(10.0, [c]).xray_path_lengths([0.0], (0.0, -700.0), d)
    chord = 2 * math.sqrt(r * r - offset * offset)
    assert abs(paths["steel"][0, 0] - chord) < TOL["rig_exact"]
    assert abs(paths["meat"][0, 0] - (10.0 - chord)) < TOL["rig_exact"]


@pytest.mark.parametrize("category", poultry.CATEGORIES)
def test_placed_contaminant_lies_under_the_surface_of_the_slab(category):
    lay = _slab(12.0)
    f = lay.fillets[0]
    lo, hi = poultry.SIZE_RANGES_MM[category]
    rng = np.random.default_rng(5)
    for size in (lo, hi):
        c = place_contaminant(rng, f, category, size)
        assert c is not None and c.category == category and c.size_mm == size and not f.contaminants
        ext = c.half_extent()
        assert max(c.axes) * 2 == pytest.approx(size)
        # the bounding box is 0.3 mm inside the meat: above the belt and under the surface
        assert -c.center[1] - ext[1] >= 0.3 - TOL["rig_exact"]
        assert -c.center[1] + ext[1] <= 12.0 - 0.3 + TOL["rig_exact"]


def test_bad_arguments_are_named():
    rig = default_rig()
    lay = _slab()
    with pytest.raises(ValueError, match="category must be one of"):
        place_contaminant(np.random.default_rng(0), lay.fillets[0], "wood", 3.0)
    with pytest.raises(ValueError, match="size must be a finite length > 0 mm"):
        place_contaminant(np.random.default_rng(0), lay.fillets[0], "bone", 0.0)
    with pytest.raises(ValueError, match="k1 must be >= k0"):
        render_xray_lines(lay, rig.xray, 5, 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match="k1 must be >= k0"):
        render_stripe_rows(lay, rig, 5, 2)
    with pytest.raises(ValueError, match="block must be >= 1"):
        next(iter_fillet_pass(lay, rig, block=0))
    with pytest.raises(ValueError, match="sample_mm must be > 0"):
        StripeCamera(rig.ccds["A1"], rig.belt_x_range, 0.0)
    with pytest.raises(ValueError, match="fillets must be >= 0"):
        simulate_recording("unused", fillets=-1)


def test_stripe_optics_is_an_immutable_value():
    with pytest.raises(dataclasses.FrozenInstanceError):
        StripeOptics().half = 3
    assert dataclasses.replace(StripeOptics(), half=3).half == 3


def test_stripe_cameras_see_the_bare_belt():
    rig = default_rig()
    cams = stripe_cameras(rig)
    assert list(cams) == list(rig.ccds)
    for name, cs in cams.items():
        assert cs.belt_rows.shape == (rig.ccds[name].width,)
        assert np.isfinite(cs.belt_rows).mean() > 0.5
        assert cs.x_lo < cs.x_hi


def test_recorded_pass_matches_its_manifest_and_its_truth(tmp_path):
    import foodvision.xray.source as source  # registers the "profiles" segment reader

    twin = RigTwin(seed=3)
    writer = RecordingWriter(tmp_path / "REC", twin.rig.public(), twin.rig.model.nominal())
    calls = []
    try:
        summary = simulate_fillets(writer, twin, 2, np.random.default_rng(1), lambda d, t: calls.append((d, t)),
                                   drop_lines=[5], drop_frames={"B2": [7]})
        path = writer.close()
    except BaseException:
        writer.abort()
        raise
    seg = source.open_fillet_pass(Recording(path))
    assert seg.n_ticks == summary["n_ticks"] and seg.first_tick == 0
    assert calls[-1] == (2, 2) and all(a <= b for (a, _), (b, _) in zip(calls, calls[1:]))
    xr = np.asarray(seg.xray_lines())
    assert (xr[5] == 0).all() and (xr[4] > 0).all()
    for cam, (code, amp) in seg.profiles().items():
        rows = decode_rows(np.asarray(code))
        # a column has a stored row exactly where the smart camera reported a peak
        assert (np.isnan(rows) == (np.asarray(amp) == 0)).all(), cam
        assert np.isfinite(rows).mean() > 0.5, cam
    code, amp = seg.profiles()["B2"]
    assert (np.asarray(code)[7] == ROW_MISSING).all() and (np.asarray(amp)[7] == 0).all()
    truth = json.loads((Path(path) / "fillets_truth.json").read_text())
    assert len(truth["fillets"]) == 2 and truth["n_ticks"] == seg.n_ticks
    counts = {c: 0 for c in poultry.CATEGORIES}
    for f in truth["fillets"]:
        for c in f["contaminants"]:
            counts[c["category"]] += 1
    assert counts == summary["n_contaminants"]


def test_layout_is_reproducible_from_its_seed():
    a = make_layout(np.random.default_rng(11), 3)
    b = make_layout(np.random.default_rng(11), 3)
    assert json.dumps(a.truth(), sort_keys=True) == json.dumps(b.truth(), sort_keys=True)
    assert all(np.array_equal(fa.grid, fb.grid) for fa, fb in zip(a.fillets, b.fillets))
