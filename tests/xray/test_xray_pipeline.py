import copy
import json

import numpy as np
import pytest
from click.testing import CliRunner
from threadpoolctl import threadpool_limits

from foodvision.io.audit import AuditLog, verify_audit_log
from foodvision.xray.detection import detect_contaminants, detection_threshold
from foodvision.xray.evaluate import evaluate
from foodvision.xray.pipeline import Inspector, InspectorConfig
from foodvision.xray.source import IterSource


def _run(mapper, lay, blocks, rig, **kw):
    src = IterSource(iter(blocks), lay.n_ticks)
    insp = Inspector(mapper, *src.xray_references(), pitch_mm=rig.pitch_mm, pixel_mm=700 / 1900,
                     config=InspectorConfig(**kw.pop("config", {})), **kw)
    with threadpool_limits(1):
        res = [r.to_dict() for r in insp.run(src)]
    return insp, res


def test_known_contaminants_detected_clean_accepted(small_pass, mapper, rig):
    lay, blocks = small_pass
    insp, res = _run(mapper, lay, blocks, rig)
    assert len(res) == 3
    ev = evaluate(lay.truth(rig.xray), res)
    assert ev["detection"]["bone"]["recall"] == 1.0
    assert ev["detection"]["metal"]["recall"] == 1.0
    assert [r["decision"] for r in res] == ["accept", "reject", "accept"]
    # each detection has position (mm), size and contrast
    d = res[1]["detections"][0]
    for k in ("along_mm", "across_mm", "size_mm", "contrast", "score", "bbox"):
        assert k in d
    # f_XL fitted from the data: Beer-Lambert slope near meat's effective mu (~0.037/mm) with beam hardening
    assert 0.03 < insp.mapping.coef_[1] < 0.045 and insp.mapping.coef_[2] < 0


def test_stream_survives_dropped_and_corrupt_frames(small_pass, mapper, rig):
    lay, blocks = small_pass
    bl = copy.deepcopy(blocks)
    k_drop = 100 + lay.tick_range(lay.fillets[0])[0]
    for b in bl[1:]:
        if b["k0"] <= k_drop < b["k1"]:
            b["xray"][k_drop - b["k0"]] = 0                       # dropped X-ray line
            b["profiles"]["A1"][0][k_drop + 1 - b["k0"]] = np.nan  # dropped CCD frame (one camera)
            b["profiles"]["B2"] = None                            # a camera missing for the whole block
        if b["k0"] <= k_drop + 300 < b["k1"]:
            b["xray"] = b["xray"][:, :100]                        # corrupt block (wrong shape)
    insp, res = _run(mapper, lay, bl, rig)
    assert k_drop in insp.bad_ticks
    # the stream went on: a product touched by bad lines is rejected (fail-safe, flagged incomplete),
    # the fillet after the corrupt stretch is inspected normally
    flagged = [r for r in res if r["bad_ticks"] > 0]
    assert flagged and all(r["decision"] == "reject" for r in flagged)
    assert all("incomplete" in " ".join(r["reasons"]) for r in flagged)
    assert res[-1]["bad_ticks"] == 0 and res[-1]["decision"] == "accept"
    assert res[-1]["ticks"][0] > k_drop + 300


def test_audit_log_records_rejects_and_verifies(small_pass, mapper, rig, tmp_path):
    lay, blocks = small_pass
    path = tmp_path / "audit.jsonl"
    with AuditLog(path, fsync=False) as log:
        insp, res = _run(mapper, lay, blocks, rig, audit=log, crops_dir=tmp_path / "crops")
    v = verify_audit_log(path)
    assert v.ok and v.n_records == sum(r["decision"] == "reject" for r in res) >= 1
    rec = json.loads(path.read_text().splitlines()[1])       # line 1: the signed run start
    for k in ("tick", "position_mm", "detections", "crop"):
        assert k in rec
    assert (tmp_path / "crops" / rec["crop"]).exists()
    lines = path.read_text().splitlines()
    lines[1] = lines[1].replace('"reject"', '"accept"')
    path.write_text("\n".join(lines) + "\n")
    assert not verify_audit_log(path).ok


def test_detector_false_alarms_on_pure_noise():
    rng = np.random.default_rng(0)
    n_img, fa = 40, 0.05
    hits = 0
    for _ in range(n_img):
        r = rng.normal(0, 1, (150, 150))
        d, info = detect_contaminants(r, np.ones_like(r), np.ones(r.shape, bool), false_alarm_rate=fa,
                                      blur_sigma_px=0.0, min_size_px=1)
        hits += bool(d)
    # random-field threshold: noise-only detections near the nominal 5 % per image (2 expected of 40)
    assert hits <= 6
    assert detection_threshold(1e-4, 10000, 1.0) > detection_threshold(1e-2, 10000, 1.0)
    with pytest.raises(ValueError, match="false_alarm_rate"):
        detection_threshold(1.5, 100, 1.0)
    with pytest.raises(ValueError, match="one shape"):
        detect_contaminants(np.zeros((3, 3)), np.zeros((3, 4)), np.ones((3, 3), bool))


def test_config_and_inspector_bad_input(mapper):
    with pytest.raises(ValueError, match="stripe_method"):
        InspectorConfig(stripe_method="x")
    with pytest.raises(ValueError, match="bright reference"):
        Inspector(mapper, np.ones(1280), np.ones(1280))
    with pytest.raises(ValueError, match="shape"):
        Inspector(mapper, np.ones(10), np.ones(10) * 2)


def test_rig_inspect_cli_json(rig, tmp_path):
    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.twin import RigTwin
    from foodvision.xray.cli import inspect

    twin = RigTwin(rig, seed=3)
    rec = tmp_path / "REC"
    w = RecordingWriter(rec, rig.public(), None)
    with threadpool_limits(1):
        s = simulate_fillets(w, twin, 2, np.random.default_rng(5), drop_lines=[40])
    w.write_json("truth.json", twin.truth())
    w.close()
    assert s["n_fillets"] == 2
    rigfile = rec / "truth.json"  # same schema as RIG.json
    res = CliRunner().invoke(inspect, [str(rec), "--rig", str(rigfile), "--json", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    for k in ("detection", "fillets", "false_positive_fillets", "baseline_uncompensated", "realtime_factor",
              "belt_speed_m_s"):
        assert k in out
    for cat in ("bone", "metal", "glass", "stone", "plastic"):
        assert "by_size_mm" in out["detection"][cat] and "recall_ge_2mm" in out["detection"][cat]
        assert {"min", "max", "n", "detected"} <= set(out["detection"][cat]["by_size_mm"][0])
    assert set(out["baseline_uncompensated"]) >= {"detection", "false_positive_fillets"}
    assert out["fillets"] == 2 and out["audit"]["ok"]
    # the twin's default sheet is the beam plane: no registration delay
    assert out["sheet_delay"] == {"applied": False, "tick_offset_range": [0.0, 0.0], "lead_ticks": 0,
                                  "back_ticks": 0, "tick_offset_sd_max": None}
    assert out["bad_ticks"] >= 1
    # results are not overwritten silently
    res2 = CliRunner().invoke(inspect, [str(rec), "--rig", str(rigfile), "--json", "--out", str(tmp_path / "o")])
    assert res2.exit_code != 0 and "force" in res2.output
    first = json.loads((tmp_path / "o" / "products.json").read_text())
    res3 = CliRunner().invoke(inspect, [str(rec), "--rig", str(rigfile), "--out", str(tmp_path / "o"), "--force",
                                        "--no-report", "--no-baseline"])
    assert res3.exit_code == 0 and "realtime factor" in res3.output
    assert "compensated" in res3.output and "baseline (uncompensated)" not in res3.output
    # without the baseline: the same decisions, no baseline figures
    summary = json.loads((tmp_path / "o" / "inspection.json").read_text())
    assert summary["baseline"] is False and summary["baseline_uncompensated"]["detection"] is None
    assert out["baseline"] is True and out["workers"] == 2
    assert set(out["cpu_seconds"]) == {"calling_thread", "workers", "reader"}
    again = json.loads((tmp_path / "o" / "products.json").read_text())
    assert [(p["decision"], p["detections"]) for p in again] == [(p["decision"], p["detections"]) for p in first]
    assert all(p["baseline_decision"] is None for p in again)


def test_stream_without_range_and_tiny_product_is_strict_json(mapper):
    """No camera data at all and a tiny absorber: flagged, rejected fail-safe, strict-JSON results."""
    from foodvision.xray.run import _finite

    n = mapper.n_pixels
    dark = np.full(n, 600, np.uint16)
    bright = np.full(n, 40600, np.uint16)
    lines = np.repeat(bright[None], 60, axis=0)
    lines[20:23, 600:606] = 20600  # half transmission on a 3 x 6 pixel spot
    insp = Inspector(mapper, dark, bright)
    res = insp.feed({"k0": 0, "k1": 60, "xray": lines, "profiles": {}}) + insp.finish()
    assert len(res) == 1 and res[0].decision == "reject" and res[0].bad_ticks > 0
    json.dumps(_finite([r.to_dict() for r in res]), allow_nan=False)
