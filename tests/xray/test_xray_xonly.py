"""X-ray-only detection on ordinary grey images rendered with the line's physics (known bones)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from foodvision.physics import RigPhysics, TubeSpectrum
from foodvision.xray.xonly import detect_xonly, estimate_polarity, read_grey
from tests.tolerances import TOL

PX = 0.4
RIG = RigPhysics(spectrum=TubeSpectrum(dk_kev=4.0))
FLAT = RIG.flat_adu()


def render(seed, shape=(256, 320), clean=False, fill=False, rig=RIG):
    """A fillet-like tissue thickness field (2-40 mm) on a PU belt, through the polychromatic physics.

    Returns the 16-bit ADU image and the planted (kind, row, col) list: 2 compact cortical-bone fragments
    (radius 1-2 mm) and 2 needles (0.6-1 mm thick, 8-20 mm long, any orientation).
    """
    rng = np.random.default_rng(seed)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w] * PX
    cy, cx = h * PX / 2, w * PX / 2
    ay, ax = (h * PX * (0.7 if fill else 0.36)), (w * PX * (0.7 if fill else 0.40))
    rr = ((yy - cy) / ay) ** 2 + ((xx - cx) / ax) ** 2
    wav = 1 + 0.25 * np.sin(xx / 17.0 + rng.uniform(0, 6)) * np.cos(yy / 23.0 + rng.uniform(0, 6))
    tissue = 30.0 * np.clip(1 - rr, 0, None) ** 0.35 * wav + 2.0 * (rr < 1)
    bone = np.zeros(shape)
    truth = []
    if not clean:
        inside = np.argwhere(rr < 0.45)
        for kind in ("fragment", "fragment", "needle", "needle"):
            i, j = inside[rng.integers(len(inside))]
            dy, dx = yy - i * PX, xx - j * PX
            if kind == "fragment":
                r = rng.uniform(1.0, 2.0)
                bone += 2 * np.sqrt(np.clip(r * r - dx * dx - dy * dy, 0, None))
            else:
                rad, length, th = rng.uniform(0.3, 0.5), rng.uniform(8, 20), rng.uniform(0, math.pi)
                along = dx * math.cos(th) + dy * math.sin(th)
                across = -dx * math.sin(th) + dy * math.cos(th)
                bone += 2 * np.sqrt(np.clip(rad * rad - across ** 2, 0, None)) * (np.abs(along) < length / 2)
            truth.append((kind, int(i), int(j)))
    bone = np.minimum(bone, tissue)
    adu = rig.render({"muscle": tissue - bone, "bone_cortical": bone, "belt_pu": np.full(shape, 3.0)}, rng)
    return adu, truth


def display(adu, bits=16, polarity="dark", flat=FLAT):
    """Transmission-bright (``dark`` bones) or attenuation-bright (``bright``) display at 8 or 16 bit."""
    t = adu / (flat * 1.05)
    if polarity == "bright":
        t = 1 - t
    full = 255 if bits == 8 else 65535
    return np.clip(np.round(t * full), 0, full).astype(np.uint8 if bits == 8 else np.uint16)


def _match(result, truth, margin_px=4):
    """Planted objects inside a detection's box (+ margin; touching objects may merge into one region), and
    detections whose box holds no planted object."""
    boxes = [d["bbox"] for d in result.detections]

    def inside(b, i, j):
        return b[0] - margin_px <= i <= b[1] + margin_px and b[2] - margin_px <= j <= b[3] + margin_px

    hits = [any(inside(b, i, j) for b in boxes) for _, i, j in truth]
    far = sum(1 for b in boxes if not any(inside(b, i, j) for _, i, j in truth))
    return hits, far


@pytest.fixture(scope="module")
def contaminated():
    return [render(s) for s in range(3)]


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_finds_fragments_and_needles(contaminated, bits, polarity):
    hits, far, kinds = [], 0, []
    for adu, truth in contaminated:
        res = detect_xonly(display(adu, bits, polarity), pixel_mm=PX)   # polarity auto
        assert res.polarity == polarity
        assert res.decision == "reject"
        h, f = _match(res, truth)
        hits += h
        far += f
        kinds += [k for k, _, _ in truth]
    frag = [h for h, k in zip(hits, kinds) if k == "fragment"]
    assert all(frag)
    assert np.mean(hits) >= TOL["xonly.recall_min"]
    assert far <= 1


def test_clean_images_accepted_at_about_the_nominal_rate():
    rejects = 0
    for s in range(12):
        adu, _ = render(1000 + s, clean=True)
        res = detect_xonly(display(adu, 16, "dark" if s % 2 else "bright"), pixel_mm=PX, false_alarm_rate=0.05)
        rejects += res.decision == "reject"
        if res.decision == "reject":   # a detection holds a seed above the threshold
            assert res.score > -math.log10(0.05) - 1e-9 and res.z_max > res.threshold
    assert rejects <= TOL["xonly.clean_rejects_max"]


def test_score_is_comparable_across_images(contaminated):
    clean = detect_xonly(display(render(77, clean=True)[0]), pixel_mm=PX)
    dirty = detect_xonly(display(contaminated[0][0]), pixel_mm=PX)
    assert dirty.score > -math.log10(0.01) > clean.score


def test_polarity_from_the_tail_when_the_product_fills_the_frame():
    adu, _ = render(5, fill=True)
    for pol in ("dark", "bright"):
        p, ev = estimate_polarity(display(adu, 16, pol))
        assert ev["method"] in ("tail", "border") and p == pol


def test_errors_name_the_parameter():
    img = display(render(3, clean=True)[0])
    with pytest.raises(ValueError, match="pixel_mm"):
        detect_xonly(img, pixel_mm=-1)
    with pytest.raises(ValueError, match="polarity"):
        detect_xonly(img, polarity="up")
    with pytest.raises(ValueError, match="false_alarm_rate"):
        detect_xonly(img, false_alarm_rate=2.0)
    with pytest.raises(ValueError, match="image"):
        detect_xonly(np.zeros((4, 4)))


def test_cli_detect_json_and_overlays(tmp_path, contaminated):
    import tifffile
    from PIL import Image

    from foodvision.cli import main

    tif = tmp_path / "dirty16.tif"
    tifffile.imwrite(tif, display(contaminated[1][0], 16, "dark"))
    png = tmp_path / "clean8.png"
    Image.fromarray(display(render(9, clean=True)[0], 8, "bright")).save(png)
    assert read_grey(png).dtype == np.uint8 and read_grey(tif).dtype == np.uint16
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["xray", "detect", str(tif), str(png), "--pixel-mm", "0.4", "--out", str(out),
                                  "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    a, b = doc["images"]
    assert a["path"] == str(tif) and a["decision"] == "reject" and a["detections"]
    assert b["decision"] == "accept" and b["score"] < a["score"]
    d = a["detections"][0]
    assert {"row", "col", "size_mm", "contrast", "score", "bbox"} <= set(d)
    assert (out / "dirty16.overlay.png").is_file() and (out / "results.json").is_file()
    # nothing is overwritten silently
    r2 = CliRunner().invoke(main, ["xray", "detect", str(tif), "--out", str(out)])
    assert r2.exit_code == 2 and "overwrite" in r2.output
    r3 = CliRunner().invoke(main, ["xray", "detect", str(tmp_path / "missing.png")])
    assert r3.exit_code == 2 and "missing.png" in r3.output
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    r4 = CliRunner().invoke(main, ["xray", "detect", str(bad)])
    assert r4.exit_code == 2 and "bad.png" in r4.output


def test_cli_photons():
    from foodvision.cli import main

    r = CliRunner().invoke(main, ["xray", "photons", "--json", "--ma", "12"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["tube_current_ma"] == 12.0 and d["absorbed"] > 0
