import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import TOL

from foodvision.sim.poultry import make_layout, render_stripe_windows, true_path_lengths
from foodvision.xray.range import FILLED, MEASURED, RangeMapper
from foodvision.xray.stripe import detect_stripe, detect_stripe_windows


@given(st.floats(3.0, 10.0), st.floats(0.7, 3.0), st.floats(20.0, 200.0))
@settings(max_examples=50, deadline=None)
def test_gaussian_estimator_exact_on_gaussian_profile(r_true, sigma, amp):
    # law: the parabola through the logs of three samples of a Gaussian peaks at its centre
    from foodvision.xray import _kernels as K

    k = int(np.floor(r_true + 0.5))
    v = amp * np.exp(-((np.array([k - 1, k, k + 1]) - r_true) ** 2) / (2 * sigma ** 2))
    d = K._subpixel(v[0], v[1], v[2], 0)
    assert abs(k + d - r_true) < TOL["xray_stripe_gaussian_exact_px"] * 10 * r_true


def test_stripe_windows_against_rendered_truth(rig):
    lay = make_layout(np.random.default_rng(2), 1, belt_x_range=tuple(rig.belt_x_range), product_mix="simple")
    k0, k1 = lay.tick_range(lay.fillets[0])
    mid = (k0 + k1) // 2
    st_ = render_stripe_windows(lay, rig, mid - 20, mid + 20, seed=5)
    errs = []
    for d in st_.values():
        # the stripe on meat is wide (subsurface scattering): the thresholded centre of gravity is the estimator
        rows, _ = detect_stripe_windows(d["window"], d["row0"], method="cog", background=6.0)
        ok = np.isfinite(rows) & np.isfinite(d["row_true"]) & d["on_meat"]
        errs.append(np.abs(rows[ok] - d["row_true"][ok]))
    e = np.concatenate(errs)
    assert e.size > 1000
    assert np.median(e) < TOL["xray_stripe_median_abs_px"]
    assert np.quantile(e, 0.95) < TOL["xray_stripe_p95_abs_px"]


def test_detect_stripe_full_frame_and_bad_input():
    img = np.zeros((40, 5), np.uint8)
    r = np.array([10.3, 12.0, 20.7, 5.5, 30.2])
    rr = np.arange(40)[:, None]
    img[:] = np.clip(200 * np.exp(-((rr - r[None]) ** 2) / (2 * 1.5 ** 2)), 0, 255).astype(np.uint8)
    rows, amp = detect_stripe(img)
    assert np.all(np.abs(rows - r) < 0.2)
    img[:, 2] = 0
    rows, _ = detect_stripe(img)
    assert np.isnan(rows[2])
    with pytest.raises(TypeError, match="uint8"):
        detect_stripe(img.astype(float))
    with pytest.raises(ValueError, match="method"):
        detect_stripe(img, method="magic")
    with pytest.raises(ValueError, match="row_range"):
        detect_stripe(img, row_range=(np.zeros(3), np.ones(3)))
    with pytest.raises(ValueError, match="row0"):
        detect_stripe_windows(np.zeros((2, 5, 7), np.uint8), np.zeros((2, 4)))


def test_range_line_against_true_surface(rig, mapper):
    lay = make_layout(np.random.default_rng(4), 1, belt_x_range=tuple(rig.belt_x_range), product_mix="simple")
    k0, k1 = lay.tick_range(lay.fillets[0])
    ticks = np.arange(k0 + 30, k1 - 30, 7)
    errs = []
    for t in ticks:
        st_ = render_stripe_windows(lay, rig, int(t), int(t) + 1, seed=int(t), want_windows=False)
        rows = {n: d["profile_row"].astype(float) for n, d in st_.items()}
        D, flag = mapper.range_lines(rows)
        Dt = true_path_lengths(lay, rig.xray, [t])
        m = (flag == MEASURED) & (Dt > 2.0)
        errs.append(np.abs(D[m] - Dt[m]))
        assert set(np.unique(flag)) <= {MEASURED, FILLED, 2}
    e = np.concatenate(errs)
    assert e.size > 500
    assert np.median(e) < TOL["xray_range_median_abs_mm"]
    assert np.mean(e > 1.0) < TOL["xray_range_frac_gt_1mm"]


def test_range_mapper_bad_input(mapper):
    with pytest.raises(ValueError, match="at least one camera"):
        RangeMapper({}, 1280)
    with pytest.raises(ValueError, match="rows of camera"):
        mapper.map_camera("A1", np.zeros((2, 3)))
    with pytest.raises(KeyError, match="no LUTs"):
        mapper.map_camera("Z9", np.zeros((2, 640)))
    with pytest.raises(ValueError, match="empty"):
        mapper.range_lines({})


def test_live_twin_full_frames_range_line(rig, mapper):
    """The fillet layout as a Scene of the rig twin: full CCD frames -> stripe -> LUTs -> range line."""
    from foodvision.sim.materials import transmission
    from foodvision.sim.twin import LiveSource, RigTwin
    from foodvision.xray.pipeline import Inspector
    from foodvision.xray.source import blocks_from_ticks

    lay = make_layout(np.random.default_rng(8), 1, belt_x_range=tuple(rig.belt_x_range), product_mix="simple")
    k0, k1 = lay.tick_range(lay.fillets[0])
    mid = (k0 + k1) // 2
    ticks = range(mid, mid + 4)
    src = LiveSource(RigTwin(rig, seed=2), lay, ticks, transmission=lambda p: transmission(p))
    insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm)
    blocks = list(blocks_from_ticks(src, mapper.n_pixels, block=8))
    assert len(blocks) == 1 and blocks[0]["xray"].shape == (4, mapper.n_pixels)
    rows = insp._rows(blocks[0])
    D, flag = mapper.range_lines(rows)
    Dt = true_path_lengths(lay, rig.xray, list(ticks))
    m = (flag == MEASURED) & (Dt > 2.0)
    e = np.abs(D[m] - Dt[m])
    assert e.size > 200
    assert np.median(e) < TOL["xray_range_median_abs_mm"]


@given(st.floats(1.5, 2.5), st.floats(-50.0, 50.0), st.floats(0.01, 0.2), st.floats(100.0, 300.0))
@settings(max_examples=25, deadline=None)
def test_fusion_exact_for_linear_luts(scale, offset, slope, row):
    """Law: LUTs linear in (col, row) and a straight stripe give a range line linear in u', exactly."""
    H, W = 480, 640
    rr, cc = np.mgrid[0:H, 0:W].astype(float)
    pos = scale * cc + offset + 0.01 * rr        # u' grows with the column
    path = slope * rr                            # D grows with the row
    m = RangeMapper({"A1": (pos, path)}, 1280)
    rows = np.full((1, W), row)
    D, flag = m.range_lines({"A1": rows})
    j = np.nonzero(flag[0] == MEASURED)[0]
    assert j.size > 100
    # the stripe row is constant, so D is constant on every measured detector pixel
    assert np.allclose(D[0, j], slope * row, atol=1e-9)
    # detector pixels outside the camera's u' span are never reported as measured
    u_lo = offset + 0.01 * row
    u_hi = scale * (W - 1) + offset + 0.01 * row
    outside = (np.arange(1280) < u_lo - 1e-9) | (np.arange(1280) > u_hi + 1e-9)
    assert not np.any(flag[0, outside] == MEASURED)
