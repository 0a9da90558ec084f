"""Recording format: round trip, dropped frames flagged, atomic and non-overwriting writes."""

import json

import numpy as np
import pytest

from foodvision.io.recording import MissingFrameError, Recording, RecordingFormatError, RecordingWriter
from foodvision.io.sources import RecordingSource, Source, flat_field


def _write(path, n=5, drop=None, overwrite=False):
    rng = np.random.default_rng(0)
    cams = {"A1": (6, 8), "B1": (6, 8)}
    frames = {c: [rng.integers(0, 255, s, dtype=np.uint8) for _ in range(n)] for c, s in cams.items()}
    lines = [rng.integers(1000, 30000, 16).astype(np.uint16) for _ in range(n)]
    with RecordingWriter(path, {"pitch_mm": 0.4, "ccds": {}}, {"n_cols": 3}, overwrite=overwrite) as w:
        seg = w.segment("calibration", cameras=cams, n_pixels=16, first_tick=10)
        seg.set_references(np.full(16, 100, np.uint16), np.full(16, 40000, np.uint16))
        for k in range(n):
            seg.add_tick(lines[k], {c: (None if drop and (c, 10 + k) in drop else frames[c][k]) for c in cams})
        w.write_json("truth.json", {"secret": 1})
    return frames, lines


def test_round_trip(tmp_path):
    frames, lines = _write(tmp_path / "rec")
    src = RecordingSource(tmp_path / "rec")
    assert isinstance(src, Source)
    assert src.ticks == range(10, 15)
    assert np.array_equal(src.xray_lines(), np.stack(lines))
    for k in range(5):
        for c in ("A1", "B1"):
            assert np.array_equal(src.ccd_frame(c, 10 + k), frames[c][k])
    dark, bright = src.xray_references()
    T = flat_field(src.xray_lines(), dark, bright)
    assert T.dtype == np.float32 and T.shape == (5, 16)
    assert (tmp_path / "rec" / "truth.json").exists()
    assert src.calibration_model == {"n_cols": 3}


def test_dropped_frame_is_named_and_flagged(tmp_path):
    _write(tmp_path / "rec", drop={("A1", 12)})
    src = RecordingSource(tmp_path / "rec")
    with pytest.raises(MissingFrameError, match=r"camera A1, frame \(tick\) 12.*dropped"):
        src.ccd_frame("A1", 12)
    with pytest.raises(MissingFrameError, match=r"camera B1, frame \(tick\) 99.*outside"):
        src.ccd_frame("B1", 99)
    ticks = list(src)
    assert len(ticks) == 5  # the stream keeps running past the bad frame
    assert ticks[2].frames["A1"] is None and "dropped_frame:A1" in ticks[2].flags
    assert ticks[3].frames["A1"] is not None and not ticks[3].flags


def test_never_overwrites_silently(tmp_path):
    _write(tmp_path / "rec")
    with pytest.raises(FileExistsError, match="--force"):
        _write(tmp_path / "rec")
    _write(tmp_path / "rec", overwrite=True)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(ValueError, match="uint8"):
        with RecordingWriter(tmp_path / "rec", {}, None) as w:
            seg = w.segment("calibration", cameras={"A1": (4, 4)}, n_pixels=8)
            seg.add_tick(np.zeros(8, np.uint16), {"A1": np.zeros((4, 4), np.float32)})
    assert list(tmp_path.iterdir()) == []


def test_bad_manifest_is_named(tmp_path):
    _write(tmp_path / "rec")
    m = json.loads((tmp_path / "rec" / "manifest.json").read_text())
    m["format_version"] = 7
    (tmp_path / "rec" / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(RecordingFormatError, match="format_version"):
        Recording(tmp_path / "rec")
    with pytest.raises(FileNotFoundError):
        Recording(tmp_path / "nope")


def test_wrong_shapes_rejected(tmp_path):
    with RecordingWriter(tmp_path / "rec", {}, None) as w:
        seg = w.segment("calibration", cameras={"A1": (4, 4)}, n_pixels=8)
        with pytest.raises(ValueError, match="xray_line"):
            seg.add_tick(np.zeros(9, np.uint16), {"A1": np.zeros((4, 4), np.uint8)})
        with pytest.raises(ValueError, match="unknown camera"):
            seg.add_tick(np.zeros(8, np.uint16), {"A1": np.zeros((4, 4), np.uint8), "Z9": None})
        with pytest.raises(ValueError, match="camera A1"):
            seg.add_tick(np.zeros(8, np.uint16), {"A1": np.zeros((5, 4), np.uint8)})
        seg.set_references(np.zeros(8, np.uint16), np.ones(8, np.uint16))
        seg.add_tick(np.zeros(8, np.uint16), {"A1": None})
    assert RecordingSource(tmp_path / "rec").ticks == range(0, 1)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=15, deadline=None)
@given(n=st.integers(1, 4), h=st.integers(2, 7), w=st.integers(2, 9), first=st.integers(0, 1000),
       drops=st.lists(st.integers(0, 3), max_size=3), seed=st.integers(0, 2 ** 16))
def test_round_trip_property(tmp_path_factory, n, h, w, first, drops, seed):
    """Whatever is written is read back bit for bit; dropped frames raise, others do not."""
    rng = np.random.default_rng(seed)
    path = tmp_path_factory.mktemp("rec") / "R"
    frames = [rng.integers(0, 256, (h, w), dtype=np.uint8) for _ in range(n)]
    lines = [rng.integers(0, 65536, 5, dtype=np.uint16) for _ in range(n)]
    dropped = {first + d for d in drops if d < n}
    with RecordingWriter(path, {}, None) as wr:
        seg = wr.segment("calibration", cameras={"A1": (h, w)}, n_pixels=5, first_tick=first)
        seg.set_references(np.zeros(5, np.uint16), np.ones(5, np.uint16))
        for k in range(n):
            seg.add_tick(lines[k], {"A1": None if first + k in dropped else frames[k]})
    src = RecordingSource(path)
    assert np.array_equal(src.xray_lines(), np.stack(lines))
    for k in range(n):
        if first + k in dropped:
            with pytest.raises(MissingFrameError):
                src.ccd_frame("A1", first + k)
        else:
            assert np.array_equal(src.ccd_frame("A1", first + k), frames[k])


@pytest.mark.parametrize("name", ["calibration/xray.tif", "calibration/ccd_A1.tif", "calibration/xray_dark.tif"])
def test_corrupt_or_truncated_file_is_named(tmp_path, name):
    _write(tmp_path / "rec")
    f = tmp_path / "rec" / name
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2] if "ccd" not in name else b"not a tiff at all")
    src = RecordingSource(tmp_path / "rec")
    with pytest.raises(RecordingFormatError, match=rf"file '{name}' is corrupt or truncated"):
        src.xray_lines()
        src.xray_references()
        src.ccd_frame("A1", 10)
