import pytest

from foodvision.io.jsonfile import read_json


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
