"""The dataset folder format: writer, loader and its error messages."""

import json

import numpy as np
import pytest
from _walnut_fixtures import small_config
from PIL import Image

from foodvision.walnut.dataset import DatasetError, WalnutDataset, load_dataset, read_image, synthesize, write_dataset


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("walnut") / "ds"
    write_dataset(out, 3, small_config(3))
    return out


def test_round_trip(folder):
    ds = load_dataset(folder)
    assert len(ds) == 12
    assert ds.counts() == {"light_meat": 3, "dark_meat": 3, "shell_inner": 3, "shell_outer": 3}
    assert set(ds.labels) == {"meat", "shell"} and ds.mm_per_px == 0.2
    assert ds.meta["generator"]["seed"] == 3 and ds.meta["generator"]["version"]
    mem = synthesize(3, small_config(3))
    for i in range(len(ds)):
        assert np.array_equal(ds.image(i), mem.image(i))   # PNG is lossless
    header = (folder / "labels.csv").read_text().splitlines()[0]
    assert header == "path,label,subtype"


def test_refuses_to_overwrite(folder):
    with pytest.raises(FileExistsError, match="overwrite"):
        write_dataset(folder, 3, small_config(1))


def _copy(folder, tmp_path):
    import shutil
    dst = tmp_path / "copy"
    shutil.copytree(folder, dst)
    return dst


def _rewrite(dst, lines):
    (dst / "labels.csv").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("row, match", [
    ("images/0000_light_meat.png,nut,light_meat", "label must be 'meat' or 'shell'"),
    ("images/0000_light_meat.png,meat,almond", "subtype must be one of"),
    ("images/0000_light_meat.png,shell,light_meat", "is a meat"),
    ("images/missing.png,meat,light_meat", "does not exist"),
    ("../outside.png,meat,light_meat", "stay inside"),
    ("/abs.png,meat,light_meat", "relative"),
    (",meat,light_meat", "empty path"),
    ("images/0000_light_meat.png,meat", "wrong number of fields"),
])
def test_bad_rows_are_named(folder, tmp_path, row, match):
    dst = _copy(folder, tmp_path)
    _rewrite(dst, ["path,label,subtype", "images/0001_light_meat.png,meat,light_meat", row])
    with pytest.raises(DatasetError, match=match) as exc:
        load_dataset(dst)
    assert "line 3" in str(exc.value)


def test_duplicate_and_unreadable(folder, tmp_path):
    dst = _copy(folder, tmp_path)
    _rewrite(dst, ["path,label,subtype", "images/0001_light_meat.png,meat,", "images/0001_light_meat.png,meat,"])
    with pytest.raises(DatasetError, match="already listed"):
        load_dataset(dst)
    (dst / "images" / "broken.png").write_bytes(b"not a png")
    _rewrite(dst, ["path,label,subtype", "images/broken.png,meat,"])
    with pytest.raises(DatasetError, match="broken.png.*cannot be read"):
        load_dataset(dst)


def test_missing_files_and_columns(folder, tmp_path):
    dst = _copy(folder, tmp_path)
    _rewrite(dst, ["path,label", "images/0001_light_meat.png,meat"])
    with pytest.raises(DatasetError, match="missing column"):
        load_dataset(dst)
    (dst / "labels.csv").unlink()
    with pytest.raises(DatasetError, match="labels.csv"):
        load_dataset(dst)
    (dst / "dataset.json").write_text(json.dumps({"format_version": 1}))
    with pytest.raises(DatasetError, match="mm_per_px"):
        load_dataset(dst)
    (dst / "dataset.json").unlink()
    with pytest.raises(DatasetError, match="sidecar"):
        load_dataset(dst)
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(tmp_path / "nowhere")


def test_a_users_folder_of_real_images(tmp_path):
    """Any folder of the form loads: colour images, unknown subtypes, extra columns."""
    from foodvision.sim.walnut import render_fragment

    (tmp_path / "pics").mkdir()
    rows = ["path,label,subtype,camera"]
    for i, sub in enumerate(["light_meat", "shell_outer"]):
        img, _ = render_fragment(np.random.default_rng(i), sub, size_mm=10)
        Image.fromarray(np.dstack([img] * 3)).save(tmp_path / "pics" / f"{i}.jpg", quality=95)
        rows.append(f"pics/{i}.jpg,{'meat' if i == 0 else 'shell'},,cam{i}")
    _rewrite(tmp_path, rows)
    (tmp_path / "dataset.json").write_text(json.dumps({"mm_per_px": 0.2, "generator": None}))
    ds = load_dataset(tmp_path)
    assert ds.subtypes == ["", ""] and ds.extra[1]["camera"] == "cam1"
    assert ds.image(0).dtype == np.uint8 and ds.image(0).ndim == 2
    assert ds.counts() == {"meat": 1, "shell": 1}


def test_16_bit_refused(tmp_path):
    p = tmp_path / "x.png"
    Image.fromarray(np.zeros((8, 8), np.uint16)).save(p)
    with pytest.raises(DatasetError, match="8-bit"):
        read_image(p)


def test_from_arrays_validates():
    with pytest.raises(ValueError, match="same length"):
        WalnutDataset.from_arrays([np.zeros((4, 4), np.uint8)], ["meat", "shell"])
    with pytest.raises(ValueError, match="label"):
        WalnutDataset.from_arrays([np.zeros((4, 4), np.uint8)], ["nut"])
