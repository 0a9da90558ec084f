"""The laser-sheet registration delay: range samples placed on the X-ray line that sees the same belt point.

A laser sheet off the beam plane (offset, tilts) puts a belt point on the stripe ``tick_offset`` ticks
before (or after) it crosses the X-ray beam (``docs/conventions.md``, ``docs/inspection.md``).  Laws of
the streaming resampler on synthetic data, then the twin's misaligned fillet pass inspected with and
without the delay, against the aligned pass and the phantom's true surface.
"""

import copy
import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from threadpoolctl import threadpool_limits
from tolerances import TOL

from foodvision.sim.poultry import iter_fillet_pass, make_layout, render_stripe_windows, true_path_lengths
from foodvision.sim.rig import LaserSpec
from foodvision.xray.pipeline import Inspector, InspectorConfig
from foodvision.xray.range import MEASURED, RangeMapper, SheetRegistration, load_rig_luts, sheet_tick_offsets
from foodvision.xray.source import IterSource

#: the misaligned sheet of these tests: 1.5 mm downstream of the beam, 3 mrad about X_w, -2 mrad about Y_w
SHEET = {"offset_mm": 1.5, "tilt_x": 3e-3, "tilt_y": -2e-3}
H, W, NPX = 480, 640, 1280


def _linear_mapper(tau_cols, scale=1.7, offset=40.0, slope=0.1):
    """LUTs with u' = scale * col + offset (no row term), D = slope * row; tick offset tau_cols[col] at every row."""
    rr, cc = np.mgrid[0:H, 0:W].astype(float)
    pos = scale * cc + offset
    path = slope * rr
    tau = np.broadcast_to(np.asarray(tau_cols, float)[None, :], (H, W)).copy()
    return RangeMapper({"A1": (pos, path)}, NPX, tick_offsets={"A1": tau})


@given(st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4), st.floats(-2.0, 2.0), st.floats(150.0, 300.0),
       st.integers(0, 50))
@settings(max_examples=40, deadline=None)
def test_registration_exact_for_a_surface_linear_in_belt_time(taus, v, r0, k0):
    """Law: the sample of frame k shows the belt at X-ray tick k + tau; a surface linear in that tick is
    recovered exactly on every X-ray line whose bracketing frames exist, whatever the (fractional) tau."""
    tau_cols = np.repeat(np.asarray(taus), W // 4)
    m = _linear_mapper(tau_cols)
    T = 40
    k = np.arange(T)[:, None]
    rows = r0 + v * (k + tau_cols[None, :])           # the stripe row the surface s(t) = 0.1 (r0 + v t) gives
    D, flag = SheetRegistration(m).register({"A1": rows}, k0=k0)
    assert D.shape == (T, NPX)
    j = np.arange(T)
    lo, hi = tau_cols.min(), tau_cols.max()
    inner = (j - hi >= 0) & (j - lo <= T - 1)         # every column has frames on both sides
    meas = flag[inner] == MEASURED
    assert meas.sum(axis=1).min() > 500
    want = 0.1 * (r0 + v * j[inner])[:, None]
    np.testing.assert_allclose(D[inner][meas], np.broadcast_to(want, meas.shape)[meas], atol=TOL["xray_sheet_exact"])


@given(st.floats(-4.6, 4.6), st.lists(st.integers(1, 23), min_size=1, max_size=6))
@settings(max_examples=30, deadline=None)
def test_streamed_registration_does_not_depend_on_the_blocks(tau, cuts):
    """Law: pushing the frames in any blocks gives the same lines as one block (constant memory meanwhile)."""
    m = _linear_mapper(np.full(W, tau) + np.linspace(0.0, 0.3, W))
    rng = np.random.default_rng(3)
    T = 60
    rows = 200 + 30 * np.sin(np.arange(T)[:, None] / 5.0) + rng.normal(0, 0.3, (T, W))
    rows[17, 100:300] = np.nan                        # a stripe gap
    D1, f1 = SheetRegistration(m).register({"A1": rows})
    reg = SheetRegistration(m)
    edges = sorted({0, T, *[c * 60 // 24 for c in cuts]})
    parts_D, parts_f = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        j0, D, f = reg.push(a, b, {"A1": rows[a:b]})
        assert j0 == max(0, a - reg.lead) and D.shape[0] == max(0, b - reg.lead - j0)
        # constant memory: after a push only the frames later ticks can need are held
        assert max(x.shape[0] for x in reg._hist["A1"]) <= reg.lead + reg.back + 1
        parts_D.append(D)
        parts_f.append(f)
    j0, D, f = reg.flush()
    parts_D.append(D)
    parts_f.append(f)
    np.testing.assert_array_equal(np.concatenate(parts_f), f1)
    np.testing.assert_array_equal(np.concatenate(parts_D), D1)


def test_zero_tick_offsets_leave_the_inspector_output_identical(small_pass, mapper, rig):
    """A tick-offset table of zeros goes through the registration path and changes nothing, bit for bit."""
    lay, blocks = small_pass
    zeros = {n: np.where(np.isfinite(p), 0.0, np.nan) for n, (p, _) in mapper.luts.items()}
    mz = RangeMapper(mapper.luts, mapper.n_pixels, tick_offsets=zeros)
    assert SheetRegistration(mz).lead == SheetRegistration(mz).back == 0
    b = blocks[1]
    rows = {n: p[0].astype(float) for n, p in b["profiles"].items()}
    D0, f0 = mapper.range_lines(rows)
    D1, f1 = SheetRegistration(mz).register(rows, k0=b["k0"])
    np.testing.assert_array_equal(f1, f0)
    np.testing.assert_array_equal(D1, D0)
    out = []
    for m in (mapper, mz):
        src = IterSource(iter(blocks), lay.n_ticks)
        insp = Inspector(m, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900)
        with threadpool_limits(1):
            out.append(([r.to_dict() for r in insp.run(src)], insp.bad_ticks, insp.mapping.coef_.tolist()))
    assert out[0] == out[1]


def test_tick_offsets_from_the_rig_files(rig):
    """truth.json's true ``laser`` and RIG.json's ``laser_sheet`` give the tables; a coplanar sheet none."""
    luts, info = load_rig_luts(rig.truth())
    assert info["tick_offsets"] is None and info["ccd_source"] == "ccd"
    mis = dataclasses.replace(rig, laser=LaserSpec(**SHEET))
    m = RangeMapper.from_rig(mis.truth())
    lo, hi = m.tick_offset_range
    # a sheet 1.5 mm downstream: the X-ray sees a point ~3.75 ticks BEFORE the CCD frame (negative offsets)
    assert -4.8 < lo < hi < -2.4
    # sign convention: tick_offset = -Z_w / pitch of the sheet point
    assert sheet_tick_offsets(0.0, 0.0, SHEET, 0.4) == pytest.approx(-1.5 / 0.4)
    assert sheet_tick_offsets(100.0, 0.0, SHEET, 0.4) == pytest.approx(-(1.5 + np.tan(-2e-3) * 100) / 0.4)
    assert sheet_tick_offsets(0.0, 20.0, SHEET, 0.4) == pytest.approx(-(1.5 + np.tan(3e-3) * -20) / 0.4)
    rigjson = {"ccd": mis.truth()["ccd"], "xray": mis.truth()["xray"], "pitch_mm": 0.4,
               "laser_sheet": {**SHEET, "applied": True}}
    luts2, info2 = load_rig_luts(rigjson)
    for n in m.luts:
        np.testing.assert_array_equal(info2["tick_offsets"][n], m.tick_offsets[n])
        np.testing.assert_array_equal(luts2[n][0], m.luts[n][0])
    assert load_rig_luts(rigjson, sheet_delay=False)[1]["tick_offsets"] is None
    with pytest.raises(KeyError, match="pitch_mm"):
        load_rig_luts({k: v for k, v in rigjson.items() if k != "pitch_mm"})
    with pytest.raises(ValueError, match="pitch_mm must be"):
        sheet_tick_offsets(0.0, 0.0, SHEET, 0.0)
    with pytest.raises(ValueError, match="offset_mm"):
        sheet_tick_offsets(0.0, 0.0, {"offset_mm": 1.0}, 0.4)


def test_bad_tick_offsets_are_named(mapper):
    tau = {n: np.zeros_like(p) for n, (p, _) in mapper.luts.items()}
    with pytest.raises(ValueError, match="lacks camera"):
        RangeMapper(mapper.luts, 1280, tick_offsets={"A1": tau["A1"]})
    with pytest.raises(ValueError, match="LUT shape"):
        RangeMapper(mapper.luts, 1280, tick_offsets={**tau, "A1": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="without LUTs"):
        RangeMapper(mapper.luts, 1280, tick_offsets={**tau, "Z9": tau["A1"]})
    with pytest.raises(ValueError, match="finite"):
        RangeMapper(mapper.luts, 1280, tick_offsets={**tau, "A1": np.full_like(tau["A1"], np.inf)})
    with pytest.raises(ValueError, match="no tick_offsets"):
        SheetRegistration(mapper)
    reg = SheetRegistration(RangeMapper(mapper.luts, 1280, tick_offsets=tau))
    reg.push(0, 4, {})
    with pytest.raises(ValueError, match="consecutive"):
        reg.push(9, 12, {})


# ----------------------------------------------------------------------------- the twin's misaligned pass
@pytest.fixture(scope="module")
def passes(rig):
    """Three clean fillets through the aligned rig and through the same rig with the misaligned sheet."""
    mis = dataclasses.replace(rig, laser=LaserSpec(**SHEET))
    with threadpool_limits(1):
        lay = make_layout(np.random.default_rng(11), 3, belt_x_range=tuple(rig.belt_x_range),
                          contaminated_fraction=0.0, product_mix="simple")
        aligned = list(iter_fillet_pass(lay, rig, seed=7, block=256))
        misaligned = list(iter_fillet_pass(lay, mis, seed=7, block=256))
    return lay, aligned, misaligned, mis


def _inspect(mapper, lay, blocks, rig, tmp, **cfg):
    src = IterSource(iter(blocks), lay.n_ticks)
    insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900,
                     config=InspectorConfig(save_crops="all", **cfg), crops_dir=tmp)
    with threadpool_limits(1):
        res = [r.to_dict() for r in insp.run(src)]
    return insp, res


def _rim_residual(lay, rig, res, crops):
    """Compensated residual (log) at the fillet rims along the belt, pooled over products, and the range error.

    Rim: measured pixels with more than 1.5 mm of true meat where the true path length changes by more
    than 0.5 mm per tick along the belt (where a misregistration shows).
    """
    r_all, e_all = [], []
    for r in res:
        z = np.load(crops / r["crop"])
        t0, u0 = int(z["tick0"]), int(z["u0"])
        n, w = z["D"].shape
        Dt = true_path_lengths(lay, rig.xray, np.arange(t0, t0 + n))[:, u0:u0 + w]
        ok = (z["flag"] == MEASURED) & np.isfinite(z["D"]) & (Dt > 1.5)
        rim = ok & (np.abs(np.gradient(Dt, axis=0)) > 0.5)
        r_all.append(z["residual"][rim])
        e_all.append(np.abs(z["D"][ok] - Dt[ok]))
    r = np.concatenate(r_all)
    return float(np.sqrt(np.mean(r ** 2))), r.size, float(np.median(np.concatenate(e_all)))


def test_misaligned_sheet_needs_the_delay_and_the_delay_restores_the_aligned_rims(passes, rig, mapper, tmp_path):
    lay, aligned, misaligned, mis = passes
    m_delay = RangeMapper.from_rig(mis.truth())
    m_none = RangeMapper.from_rig(mis.truth(), sheet_delay=False)   # sheet-corrected LUTs, frame k -> line k
    assert m_delay.tick_offsets and not m_none.tick_offsets
    runs = {}
    for name, m, blocks in (("aligned", mapper, aligned), ("delay", m_delay, misaligned),
                            ("no_delay", m_none, misaligned)):
        d = tmp_path / name
        insp, res = _inspect(m, lay, blocks, rig, d)
        runs[name] = (res, *_rim_residual(lay, rig, res, d))
    rms = {k: v[1] for k, v in runs.items()}
    assert runs["aligned"][2] > 150 and runs["delay"][2] > 150
    # without the delay the rims along the belt are misregistered by ~3.75 ticks: residual several times worse
    assert rms["no_delay"] > TOL["xray_sheet_nodelay_rim_factor"] * rms["aligned"]
    # with it they are back to the aligned rig's level, and so are the decisions (all three fillets clean)
    assert rms["delay"] < TOL["xray_sheet_delay_rim_factor"] * rms["aligned"]
    assert [r["decision"] for r in runs["delay"][0]] == [r["decision"] for r in runs["aligned"][0]] == ["accept"] * 3
    assert runs["delay"][3] < TOL["xray_range_median_abs_mm"]
    assert runs["no_delay"][3] > TOL["xray_sheet_nodelay_range_factor"] * runs["delay"][3]


def test_registered_range_line_matches_the_true_surface_at_the_xray_line(passes):
    """The test of test_xray_stripe_range.py on the misaligned sheet: rendered stripe windows -> the pipeline's
    own estimator -> LUTs -> registered range line, against the phantom's true path length at the X-ray line."""
    from foodvision.xray.stripe import detect_stripe_windows

    lay, _, _, mis = passes
    m_delay = RangeMapper.from_rig(mis.truth())
    m_none = RangeMapper.from_rig(mis.truth(), sheet_delay=False)
    errs = {"delay": [], "none": []}
    for f in lay.fillets[:2]:
        k0, k1 = lay.tick_range(f)
        a = k0 + 20
        st_ = render_stripe_windows(lay, mis, a, a + 90, seed=a)
        rows = {n: detect_stripe_windows(d["window"], d["row0"], method="cog", background=6.0)[0]
                for n, d in st_.items()}
        Dt = true_path_lengths(lay, mis.xray, np.arange(a, a + 90))
        for key, D, flag in (("delay", *SheetRegistration(m_delay).register(rows, k0=a)),
                             ("none", *m_none.range_lines(rows))):
            msk = (flag == MEASURED) & (Dt > 2.0)
            msk[:6] = msk[-6:] = False                 # lines whose frames lie outside the rendered stretch
            errs[key].append(np.abs(D[msk] - Dt[msk]))
    e = np.concatenate(errs["delay"])
    e0 = np.concatenate(errs["none"])
    assert e.size > 5000
    assert np.median(e) < TOL["xray_range_median_abs_mm"]
    assert np.mean(e > 1.0) < TOL["xray_range_frac_gt_1mm"]
    # without the delay the same pixels are clearly worse (the fillet's ends along the belt)
    assert np.mean(e0 > 1.0) > 2 * max(np.mean(e > 1.0), 0.005)


def test_delayed_stream_survives_dropped_and_corrupt_frames(passes, rig):
    """With the delay, a dropped X-ray line, a dropped CCD frame, a missing camera and a corrupt block
    are flagged, the stream goes on, memory stays bounded (the queue holds ``lead`` lines)."""
    lay, _, misaligned, mis = passes
    m = RangeMapper.from_rig(mis.truth())
    bl = copy.deepcopy(misaligned)
    k_drop = 100 + lay.tick_range(lay.fillets[0])[0]
    for b in bl[1:]:
        if b["k0"] <= k_drop < b["k1"]:
            b["xray"][k_drop - b["k0"]] = 0
            b["profiles"]["A1"][0][k_drop + 1 - b["k0"]] = np.nan
            b["profiles"]["B2"] = None
        if b["k0"] <= k_drop + 300 < b["k1"]:
            b["xray"] = b["xray"][:, :100]
            b["profiles"]["A2"] = (b["profiles"]["A2"][0][:, :10], b["profiles"]["A2"][1])  # wrong shape
    src = IterSource(iter(bl), lay.n_ticks)
    insp = Inspector(m, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900)
    res = []
    with threadpool_limits(1):
        for b in src.blocks():
            res += [r.to_dict() for r in insp.feed(b)]
            held = sum(a.shape[0] for a in insp._xq_A)
            assert held == insp._reg.lead
            assert max(x.shape[0] for v in insp._reg._hist.values() for x in v) <= insp._reg._keep
        res += [r.to_dict() for r in insp.finish()]
    assert insp.ticks_seen == lay.n_ticks
    assert k_drop in insp.bad_ticks
    flagged = [r for r in res if r["bad_ticks"] > 0]
    assert flagged and all(r["decision"] == "reject" for r in flagged)
    assert res[-1]["bad_ticks"] == 0 and res[-1]["decision"] == "accept"
    assert res[-1]["ticks"][0] > k_drop + 300


def test_inspect_recording_applies_the_delay_of_the_rig_file(rig, tmp_path):
    """``rig inspect``'s entry point reads the sheet from the rig file (here the twin's truth.json) and says so."""
    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.twin import RigTwin
    from foodvision.xray.run import inspect_recording

    mis = dataclasses.replace(rig, laser=LaserSpec(**SHEET))
    twin = RigTwin(mis, seed=3)
    rec = tmp_path / "REC"
    w = RecordingWriter(rec, mis.public(), None)
    with threadpool_limits(1):
        simulate_fillets(w, twin, 1, np.random.default_rng(5), layout_kwargs={"contaminated_fraction": 0.0})
    w.write_json("truth.json", twin.truth())
    w.close()
    with threadpool_limits(1):
        s = inspect_recording(rec, rec / "truth.json", tmp_path / "o", report=False)
        s0 = inspect_recording(rec, rec / "truth.json", tmp_path / "o0", report=False, sheet_delay=False)
    assert s["sheet_delay"]["applied"] and s["sheet_delay"]["lead_ticks"] == 5 and s["sheet_delay"]["back_ticks"] == 0
    assert s["lut_cameras"] == "ccd+laser" and s["laser_sheet"]["offset_mm"] == 1.5
    assert not s0["sheet_delay"]["applied"]
    assert s["fillets"] == 1 and s["false_positive_fillets"] == 0.0 and s["audit"]["ok"]
    # the rig file is read before the output folder is touched: a bad one loses no earlier audit log
    log = (tmp_path / "o" / "audit.jsonl").read_bytes()
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        inspect_recording(rec, tmp_path / "bad.json", tmp_path / "o", report=False, force=True)
    assert (tmp_path / "o" / "audit.jsonl").read_bytes() == log
