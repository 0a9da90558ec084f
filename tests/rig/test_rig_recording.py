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


# --------------------------------------------------------------------------- hostile manifests
def _edit_manifest(rec, fn):
    mp = rec / "manifest.json"
    m = json.loads(mp.read_text())
    fn(m)
    mp.write_text(json.dumps(m))


@pytest.mark.parametrize("rel, why", [
    ("../../../../../../etc/passwd", "outside the recording"),
    ("/etc/passwd", "absolute path"),
    ("/dev/zero", "absolute path"),
    ("calibration", "not a regular file"),
    (7, "must be a relative file path"),
])
@pytest.mark.parametrize("key", ["xray", "ccd"])
def test_manifest_paths_stay_inside_the_recording(tmp_path, rel, why, key):
    rec = tmp_path / "rec"
    _write(rec)

    def edit(m):
        if key == "ccd":
            m["segments"][0]["ccd"]["A1"] = rel
        else:
            m["segments"][0]["xray"] = rel
    _edit_manifest(rec, edit)
    src = RecordingSource(rec)
    with pytest.raises(RecordingFormatError, match=why) as ei:
        src.ccd_frame("A1", 10) if key == "ccd" else src.xray_lines()
    assert "root:" not in str(ei.value)  # no byte of /etc/passwd is printed


def test_manifest_symlink_out_of_the_recording_is_refused(tmp_path):
    rec = tmp_path / "rec"
    _write(rec)
    outside = tmp_path / "secret.tif"
    (rec / "calibration" / "xray.tif").rename(outside)
    (rec / "calibration" / "xray.tif").symlink_to(outside)
    with pytest.raises(RecordingFormatError, match="outside the recording"):
        RecordingSource(rec).xray_lines()


def test_frames_of_another_shape_than_ccd_shape_are_refused(tmp_path):
    """A stack of 6 x 8 frames under a manifest that says 12 x 16: refused, naming both shapes."""
    rec = tmp_path / "rec"
    _write(rec)
    _edit_manifest(rec, lambda m: m["segments"][0]["ccd_shape"].update(A1=[12, 16]))
    src = RecordingSource(rec)
    with pytest.raises(RecordingFormatError, match=r"6 x 8 pixels .* ccd_shape of camera A1 is 12 x 16"):
        src.ccd_frame("A1", 10)
    assert src.ccd_frame("B1", 10).shape == (6, 8)


def test_uint16_frames_are_a_message(tmp_path):
    import tifffile

    rec = tmp_path / "rec"
    _write(rec)
    tifffile.imwrite(rec / "calibration" / "ccd_A1.tif", np.zeros((5, 6, 8), np.uint16))
    with pytest.raises(RecordingFormatError, match="uint16 frames; CCD frames of a recording are uint8"):
        RecordingSource(rec).ccd_frame("A1", 10)


@pytest.mark.parametrize("key, value, match", [
    ("first_tick", -3, r"'first_tick' = -3; it must be an integer >= 0"),
    ("first_tick", 1.5, r"'first_tick' = 1.5"),
    ("n_ticks", 0, r"'n_ticks' = 0; it must be an integer >= 1"),
    ("dropped_lines", [10, 99], r"'dropped_lines' with 99"),
    ("dropped_lines", [-1], r"'dropped_lines' with -1"),
    ("dropped_lines", "all", r"'dropped_lines' with 'all'"),
    ("dropped_lines", [11, 11], r"distinct"),
    ("dropped_frames", {"A1": [3]}, r"'dropped_frames' of camera A1"),
    ("n_ticks", None, r"lacks 'n_ticks' \(the number of encoder ticks"),
    ("first_tick", None, r"lacks 'first_tick' \(the encoder count"),
])
def test_nonsense_tick_fields_are_refused(tmp_path, key, value, match):
    rec = tmp_path / "rec"
    _write(rec)

    def edit(m):
        if value is None:
            del m["segments"][0][key]
        else:
            m["segments"][0][key] = value
    _edit_manifest(rec, edit)
    with pytest.raises(RecordingFormatError, match=match):
        RecordingSource(rec)


@pytest.mark.parametrize("value, match", [
    ("1", r"the string '1': write the number 1 without quotes"),
    (True, r"format_version True"),
])
def test_format_version_message(tmp_path, value, match):
    rec = tmp_path / "rec"
    _write(rec)
    _edit_manifest(rec, lambda m: m.update(format_version=value))
    with pytest.raises(RecordingFormatError, match=match):
        Recording(rec)


@pytest.mark.parametrize("value", [-0.4, 0, float("nan"), "0.4", None])
def test_nonsense_pitch_is_refused(tmp_path, value):
    rec = tmp_path / "rec"
    _write(rec)
    _edit_manifest(rec, lambda m: m["rig"].update(pitch_mm=value))
    with pytest.raises(RecordingFormatError, match=r"rig 'pitch_mm' = .*finite number > 0"):
        Recording(rec)


@pytest.mark.parametrize("shape", [5, [6], [6, "8"], [0, 8]])
def test_nonsense_ccd_shape_is_a_message(tmp_path, shape):
    rec = tmp_path / "rec"
    _write(rec)
    _edit_manifest(rec, lambda m: m["segments"][0]["ccd_shape"].update(A1=shape))
    with pytest.raises(RecordingFormatError, match=r"ccd_shape .* for camera A1; it must be \[rows, columns\]"):
        RecordingSource(rec)


def test_ccd_shape_must_match_the_rig_sensor(tmp_path):
    """Frames and ccd_shape both resampled by 2: the rig's sensor size (640 x 480) disagrees."""
    rec = tmp_path / "rec"
    _write(rec)

    def edit(m):
        m["rig"]["ccds"] = {"A1": {"width": 16, "height": 12}}
    _edit_manifest(rec, edit)
    with pytest.raises(RecordingFormatError, match=r"ccd_shape \[6, 8\] for camera A1 .* sensor is 12 x 16"):
        Recording(rec)
