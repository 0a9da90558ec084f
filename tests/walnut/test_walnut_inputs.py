"""Hostile inputs to ``walnut synth | train | classify`` and ``texture features``: messages, limits, and the
good images' results kept when one image is refused."""

import json

import numpy as np
import pytest
import tifffile
from click.testing import CliRunner
from diskfull import fill, run_cli, tiny_fs  # noqa: F401 (tiny_fs is a fixture)
from PIL import Image

from foodvision.cli import main


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("walnut-inputs")
    data = root / "ds"
    r = CliRunner().invoke(main, ["walnut", "synth", "--out", str(data), "--seed", "2", "--scale", "0.05", "--json"])
    assert r.exit_code == 0, r.output
    model = root / "m.skops"
    r = CliRunner().invoke(main, ["walnut", "train", str(data), "--out", str(model), "--n-features", "4", "--json"])
    assert r.exit_code == 0, r.output
    good = sorted((data / "images").glob("*.png"))[:2]
    return data, model, good


def _classify(model, *paths, extra=()):
    r = CliRunner().invoke(main, ["walnut", "classify", str(model), *map(str, paths), "--json", *extra])
    return r, (json.loads(r.stdout) if r.stdout.strip().startswith("{") else None)


def test_multipage_tiff_is_refused_naming_the_pages(trained, tmp_path):
    _, model, good = trained
    img = np.asarray(Image.open(good[0]))
    mp = tmp_path / "stack.tif"
    tifffile.imwrite(mp, np.stack([img, 255 - img, img]), photometric="minisblack")
    r, c = _classify(model, mp, good[1])
    assert r.exit_code == 1, r.output
    assert [x["status"] for x in c["results"]] == ["error", "ok"]
    assert "stack.tif" in c["results"][0]["error"] and "3 pages" in c["results"][0]["error"]


def test_image_over_the_pixel_limit_keeps_the_good_results(trained, tmp_path):
    """One image over Pillow's own limit (179 Mpx: a decompression bomb) and one over ours: both are error
    entries naming the file and the size; the good image is classified, exit 1."""
    _, model, good = trained
    bomb = tmp_path / "bomb.png"
    Image.new("L", (14000, 13000), 255).save(bomb)  # 182 Mpx, ~1 MB compressed
    big = tmp_path / "big.png"
    Image.new("L", (3000, 3000), 255).save(big)
    r, c = _classify(model, good[0], bomb, big, extra=("--max-pixels", "4000000"))
    assert r.exit_code == 1, r.output
    st = [x["status"] for x in c["results"]]
    assert st == ["ok", "error", "error"]
    assert "bomb.png" in c["results"][1]["error"] and "14000 x 13000" in c["results"][1]["error"]
    assert "--max-pixels" in c["results"][2]["error"] and "3000 x 3000" in c["results"][2]["error"]
    r, c = _classify(model, big, extra=("--max-pixels", "9000000"))
    assert "megapixels" not in json.dumps(c["results"])  # the limit is raised: the image is read


def test_a_folder_given_to_classify_is_a_message(trained, tmp_path):
    data, model, good = trained
    r, c = _classify(model, data / "images", good[0])
    assert r.exit_code == 1
    assert c["results"][0]["status"] == "error" and "is a folder, not an image file" in c["results"][0]["error"]
    assert c["results"][1]["status"] == "ok"


def test_train_out_in_a_missing_folder_is_refused_before_the_work(trained, tmp_path):
    data, _, _ = trained
    r = CliRunner().invoke(main, ["walnut", "train", str(data), "--out", str(tmp_path / "no" / "such" / "m.skops")])
    assert r.exit_code == 2 and "does not exist; create it first" in r.output
    assert "segmentation" not in r.output  # refused before the features were computed


def test_texture_out_in_a_missing_folder_and_limits(trained, tmp_path):
    _, _, good = trained
    r = CliRunner().invoke(main, ["texture", "features", str(good[0]), "--out", str(tmp_path / "no" / "f.csv")])
    assert r.exit_code == 2 and "does not exist; create it first" in r.output
    big = tmp_path / "big.png"
    Image.new("L", (3000, 2000), 128).save(big)
    trunc = tmp_path / "trunc.tif"
    tifffile.imwrite(trunc, np.zeros((300, 300), np.uint8))
    trunc.write_bytes(trunc.read_bytes()[:2000])
    out = tmp_path / "f.csv"
    r = CliRunner().invoke(main, ["texture", "features", str(good[0]), str(big), str(trunc), "--out", str(out),
                                  "--max-pixels", "1000000", "--json"])
    assert r.exit_code == 0, r.output
    rows = out.read_text().splitlines()[1:]
    assert rows[0].split(",")[1] == "ok"
    assert "big.png" in rows[1] and "over the limit of 1 megapixels" in rows[1]
    assert "trunc.tif" in rows[2] and "truncated" in rows[2]


def test_synth_fragment_size_limit(tmp_path):
    r = CliRunner().invoke(main, ["walnut", "synth", "--out", str(tmp_path / "ds"), "--min-size-mm", "2000",
                                  "--max-size-mm", "2000"])
    assert r.exit_code == 1 and "--max-fragment-px" in r.output and "10000 pixels across" in r.output
    assert not (tmp_path / "ds").exists()


def test_disk_full_sort_is_a_message(trained, tiny_fs):
    _, model, _ = trained
    fill(tiny_fs)
    r = run_cli("walnut", "sort", "--simulate", "--seconds", "1", "--model", model, "--out", tiny_fs / "runs", "--json")
    assert r.returncode == 1, r.stderr
    assert "disk full" in r.stderr and str(tiny_fs) in r.stderr and "Traceback" not in r.stderr
