"""``foodvision texture features``."""

import csv
import json

import numpy as np
import tifffile
from _texture_strategies import make_case
from click.testing import CliRunner

from foodvision.cli import main
from foodvision.texture import FEATURE_NAMES, extract
from foodvision.texture.background import otsu_foreground


def _write(tmp_path):
    paths = []
    for k in range(3):
        img, _ = make_case(40, 36, k, "none", 1.0)
        p = tmp_path / f"frag{k}.tif"
        tifffile.imwrite(p, img)
        paths.append(p)
    bad = tmp_path / "broken.tif"
    bad.write_bytes(b"not a tiff")
    return paths, bad


def test_features_csv_flags_bad_files_and_refuses_overwrite(tmp_path):
    paths, bad = _write(tmp_path)
    out = tmp_path / "features.csv"
    r = CliRunner().invoke(main, ["texture", "features", *map(str, paths), str(bad), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output.strip().splitlines()[-1])
    assert summary == {"out": str(out), "n_images": 4, "n_ok": 3, "n_failed": 1, "n_features": 56}
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:3] == ["path", "status", "lbp_0"] and len(rows[0]) == 58
    first = np.array([float(rows[0][n]) for n in FEATURE_NAMES])
    np.testing.assert_array_equal(first, extract(tifffile.imread(paths[0])))
    assert rows[3]["status"].startswith("error") and rows[3]["lbp_0"] == ""
    # nothing is overwritten silently
    r2 = CliRunner().invoke(main, ["texture", "features", str(paths[0]), "--out", str(out)])
    assert r2.exit_code != 0 and "--force" in r2.output
    r3 = CliRunner().invoke(main, ["texture", "features", str(paths[0]), "--out", str(out), "--force",
                                   "--features", "lbp_9,gabor", "--json"])
    assert r3.exit_code == 0 and json.loads(r3.output.strip().splitlines()[-1])["n_features"] == 9


def test_mask_from_background_and_bad_feature_name(tmp_path):
    img = np.full((60, 60), 230, np.uint8)
    frag, _ = make_case(30, 30, 4, "none", 1.0)
    img[15:45, 15:45] = frag // 2                  # dark fragment on a bright backlight
    p = tmp_path / "frag.tif"
    tifffile.imwrite(p, img)
    m = otsu_foreground(img)
    assert m[15:45, 15:45].mean() > 0.9 and not m[:10].any()
    out = tmp_path / "f.csv"
    r = CliRunner().invoke(main, ["texture", "features", str(p), "--out", str(out), "--mask-from-background"])
    assert r.exit_code == 0, r.output
    with open(out, newline="") as fh:
        row = next(csv.DictReader(fh))
    np.testing.assert_array_equal([float(row[n]) for n in FEATURE_NAMES], extract(img, m))
    r = CliRunner().invoke(main, ["texture", "features", str(p), "--out", str(tmp_path / "g.csv"),
                                  "--features", "nope"])
    assert r.exit_code != 0 and "unknown feature" in r.output
