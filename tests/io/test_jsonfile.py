import dataclasses
import json
import math
from pathlib import Path, PurePosixPath

import numpy as np
import pytest

from foodvision.io.atomic import atomic_write_json, json_default
from foodvision.io.jsonfile import read_json, to_jsonable


def test_read_json_names_the_file_and_what_it_should_be(tmp_path):
    p = tmp_path / "RIG.json"
    with pytest.raises(FileNotFoundError, match=r"rig file '.*RIG.json' does not exist: run it"):
        read_json(p, "rig file", hint="run it")
    p.write_text("{not json")
    with pytest.raises(ValueError, match=r"rig file '.*RIG.json' is not valid JSON"):
        read_json(p, "rig file")
    p.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="is not valid JSON"):
        read_json(p, "rig file")
    p.write_text('{"ccd": {}, "xray": {"f": 1}}')
    assert read_json(p, "rig file") == {"ccd": {}, "xray": {"f": 1}}


# ----------------------------------------------------------------------------- to_jsonable


@dataclasses.dataclass
class _Point:
    name: str
    xy: np.ndarray
    where: Path


def _old_calibration_clean(obj):
    """The calibration-file sanitiser as it was: numpy -> Python, non-finite -> None, keys str()."""
    if isinstance(obj, dict):
        return {str(k): _old_calibration_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_old_calibration_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _old_calibration_clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _old_summary_clean(v):
    """The sorter-summary sanitiser as it was (dicts and lists; floats non-finite -> None)."""
    if isinstance(v, dict):
        return {k: _old_summary_clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_old_summary_clean(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def test_numpy_scalars_and_arrays_become_python_values():
    out = to_jsonable({"f32": np.float32(0.25), "i64": np.int64(7), "b": np.bool_(True), "u8": np.uint8(3),
                       "arr": np.arange(6, dtype=np.int16).reshape(2, 3), "t": (1, np.float64(2.5))})
    assert out == {"f32": 0.25, "i64": 7, "b": True, "u8": 3, "arr": [[0, 1, 2], [3, 4, 5]], "t": [1, 2.5]}
    assert type(out["i64"]) is int and type(out["b"]) is bool and type(out["f32"]) is float
    assert type(out["arr"][0][0]) is int
    json.dumps(out, allow_nan=False)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -np.inf, np.float32("nan")])
def test_nonfinite_policy(value):
    assert to_jsonable({"x": [value]}) == {"x": [None]}
    kept = to_jsonable({"x": [value]}, nonfinite="keep")["x"][0]
    assert isinstance(kept, float) and not math.isfinite(kept)
    with pytest.raises(ValueError, match=r"\$\.x\[0\].*not a finite number"):
        to_jsonable({"x": [value]}, nonfinite="raise")
    with pytest.raises(ValueError, match="nonfinite must be one of"):
        to_jsonable(1.0, nonfinite="zero")


def test_paths_dataclasses_and_keys():
    p = _Point("a", np.array([1.0, np.nan]), Path("/tmp/x.json"))
    assert to_jsonable(p) == {"name": "a", "xy": [1.0, None], "where": "/tmp/x.json"}
    assert to_jsonable(PurePosixPath("a/b")) == "a/b"
    assert to_jsonable({1: "a", 2.5: "b", None: "d", np.int64(4): "e"}) == {"1": "a", "2.5": "b", "null": "d",
                                                                             "4": "e"}
    assert to_jsonable({True: "c"}) == {"true": "c"}
    # keys are spelled as json.dumps spells them
    for d in ({1: 0, 2.5: 0, None: 0}, {False: 0}):
        assert list(to_jsonable(d)) == list(json.loads(json.dumps(d)))


def test_input_is_not_changed_and_unknown_types_are_named():
    a = np.array([1.0, np.inf])
    d = {"a": a, "l": [np.float64("nan")]}
    to_jsonable(d)
    assert np.isinf(a[1]) and math.isnan(d["l"][0])
    with pytest.raises(TypeError, match=r"\$\.k\[1\]: object of type set"):
        to_jsonable({"k": [1, {2}]})
    with pytest.raises(TypeError, match="complex"):
        to_jsonable(np.complex128(1 + 2j))
    with pytest.raises(TypeError, match="dtype"):
        to_jsonable(np.array(["a"], dtype=object))


def test_same_output_as_each_former_sanitiser():
    rng = np.random.default_rng(3)
    doc = {"f": np.float64(3.5), "k": -1.2e-4, "R": rng.normal(size=(3, 3)), "T": [np.float32(1.5), 2, None],
           "name": "A1", "ok": True, "nested": {"n": np.int32(4), "bad": float("nan"), "lst": [np.inf, 1.0]},
           "std": {"f": np.float64("nan")}}
    # calibration files: non-finite -> null
    assert to_jsonable(doc) == _old_calibration_clean(doc)
    # sorter summaries: dicts, lists, floats, ints (no arrays, no tuples)
    summ = {"rate": np.float64(0.01), "n": np.int64(3), "none": None, "lat": [float("nan"), np.float32(2.0)],
            "by": {"x": {"g": 1.5, "p": np.int64(2)}}, "s": "a"}
    assert to_jsonable(summ, nonfinite="null") == _old_summary_clean(summ)
    # the json.dumps default hook (audit records, --json output, rig demo): same text as before
    rec = {"a": np.arange(3), "b": np.float32(0.1), "p": Path("x/y"), "nan": np.array([np.nan])}

    def old_default(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError

    assert json.dumps(rec, default=json_default) == json.dumps(rec, default=old_default)
    assert json.dumps(rec, default=json_default) == json.dumps(rec, default=lambda o: np.asarray(o).tolist()
                                                               if not isinstance(o, Path) else str(o))
    with pytest.raises(ValueError):  # allow_nan=False still refuses NaN that reaches json.dumps
        json.dumps(rec, default=json_default, allow_nan=False)
    with pytest.raises(TypeError):
        json.dumps({"s": {1}}, default=json_default)


def test_atomic_write_json_writes_numpy_and_dataclasses(tmp_path):
    p = atomic_write_json(tmp_path / "a.json", {"p": _Point("b", np.zeros(2), Path("q")), "i": np.int8(1)})
    assert json.loads(p.read_text()) == {"p": {"name": "b", "xy": [0.0, 0.0], "where": "q"}, "i": 1}
