"""The ``foodvision`` logger hierarchy and its set-up by the command line (foodvision._log)."""

import ast
import datetime as dt
import io
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

import foodvision
from foodvision import _log

SRC = Path(foodvision.__file__).parent


@pytest.fixture(autouse=True)
def _clean_logging():
    yield
    _log.reset()


def _emit_all(name="foodvision.test"):
    lg = logging.getLogger(name)
    lg.debug("a debug record")
    lg.info("an info record")
    lg.warning("a warning record")


@pytest.mark.parametrize(("verbosity", "shown"), [(0, ["warning"]), (1, ["info", "warning"]),
                                                  (2, ["debug", "info", "warning"]), (3, ["debug", "info", "warning"])])
def test_stderr_level_follows_the_count_of_v(verbosity, shown):
    buf = io.StringIO()
    _log.configure(verbosity, stream=buf)
    _emit_all()
    got = [line.split()[0].lower() for line in buf.getvalue().splitlines()]
    assert got == shown
    assert "foodvision.test: a warning record" in buf.getvalue()


def test_records_outside_the_hierarchy_are_not_handled():
    buf = io.StringIO()
    _log.configure(2, stream=buf)
    logging.getLogger("somebody.else").warning("not ours")
    logging.getLogger("foodvisionary").warning("not ours either")
    assert buf.getvalue() == ""


def test_json_lines_hold_time_level_logger_message_extra_and_exception():
    buf = io.StringIO()
    _log.configure(1, json_lines=True, stream=buf)
    lg = logging.getLogger("foodvision.demo")
    before = dt.datetime.now(dt.UTC)
    lg.info("run %s, section %s", "run-007", "rig", extra={"run_id": "run-007", "section": "rig", "n": 3})
    try:
        raise RuntimeError("boom")
    except RuntimeError:
        lg.error("failed", exc_info=True, extra={"run_id": "run-007", "path": Path("/x/y")})
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2
    first, second = (json.loads(line) for line in lines)
    assert list(first)[:4] == ["time", "level", "logger", "message"]
    assert first["level"] == "INFO" and first["logger"] == "foodvision.demo"
    assert first["message"] == "run run-007, section rig"
    assert (first["run_id"], first["section"], first["n"]) == ("run-007", "rig", 3)
    t = dt.datetime.fromisoformat(first["time"])
    assert t.tzinfo is not None and abs((t - before).total_seconds()) < 3600
    assert second["level"] == "ERROR" and second["run_id"] == "run-007"
    assert "RuntimeError: boom" in second["exception"] and "Traceback" in second["exception"]
    assert second["path"] == repr(Path("/x/y"))          # not JSON-able: written as its repr


def test_log_file_is_appended_never_truncated_and_gets_info_by_default(tmp_path):
    path = tmp_path / "fv.log"
    path.write_text("an earlier line\n")
    buf = io.StringIO()
    _log.configure(0, log_file=path, stream=buf)
    _emit_all()
    _log.reset()
    _log.configure(0, log_file=path, json_lines=True, stream=buf)
    logging.getLogger("foodvision.x").info("second run", extra={"run_id": "r2"})
    _log.reset()
    lines = path.read_text().splitlines()
    assert lines[0] == "an earlier line"
    assert any("INFO foodvision.test: an info record" in ln for ln in lines)
    assert not any("debug record" in ln for ln in lines)              # -vv needed for DEBUG
    assert json.loads(lines[-1])["run_id"] == "r2"
    assert buf.getvalue().count("\n") == 1                            # stderr: the warning only


def test_log_file_gets_debug_with_vv(tmp_path):
    path = tmp_path / "fv.log"
    _log.configure(2, log_file=path, stream=io.StringIO())
    _emit_all()
    _log.reset()
    assert "a debug record" in path.read_text()


def test_configure_replaces_its_own_handlers_and_keeps_others():
    lg = logging.getLogger("foodvision")
    foreign = logging.NullHandler()
    lg.addHandler(foreign)
    try:
        buf1, buf2 = io.StringIO(), io.StringIO()
        _log.configure(0, stream=buf1)
        _log.configure(0, stream=buf2)
        logging.getLogger("foodvision.x").warning("once")
        assert buf1.getvalue() == "" and buf2.getvalue().count("once") == 1
        _log.reset()
        assert foreign in lg.handlers and lg.level == logging.NOTSET
    finally:
        lg.removeHandler(foreign)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2"])
def test_bad_verbosity_names_the_parameter(bad):
    with pytest.raises(ValueError, match="verbosity"):
        _log.configure(bad)


def test_bad_log_file_says_what_to_fix(tmp_path):
    with pytest.raises(ValueError, match="does not exist; create it first"):
        _log.configure(0, log_file=tmp_path / "missing" / "fv.log")
    with pytest.raises(ValueError, match="must be a file path"):
        _log.configure(0, log_file=tmp_path)


def _foodvision(*args, cwd):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "foodvision", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


def test_cli_options_set_up_logging_for_the_command(tmp_path):
    """`foodvision -vv --log-file F --log-json demo` logs the run with its run_id, in JSON, in F and on stderr."""
    log = tmp_path / "fv.jsonl"
    r = _foodvision("-vv", "--log-file", str(log), "--log-json", "demo", "--out", str(tmp_path / "demo"),
                    "--only", "calibration_points", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    records = [json.loads(line) for line in log.read_text().splitlines()]
    # stderr holds the same records (and possibly Python warnings of libraries, not ours)
    assert records == [json.loads(line) for line in r.stderr.splitlines() if line.startswith("{")]
    assert records[0]["level"] == "DEBUG" and records[0]["command"] == "demo"
    demo = [rec for rec in records if rec["logger"] == "foodvision.demo"]
    assert [rec.get("section") for rec in demo] == [None, "calibration_points"]
    assert {rec["run_id"] for rec in demo} == {"run-001"}
    assert demo[1]["status"] == "ok" and demo[1]["seconds"] >= 0


def test_cli_default_logs_nothing_below_warning(tmp_path):
    r = _foodvision("demo", "--out", str(tmp_path / "demo"), "--only", "calibration_points", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "foodvision" not in r.stderr          # no record of ours below WARNING reached stderr


def test_cli_bad_log_file_is_a_usage_error(tmp_path):
    r = _foodvision("--log-file", str(tmp_path / "missing" / "fv.log"), "calib", "--help", cwd=tmp_path)
    assert r.returncode == 2
    assert "--log-file" in r.stderr


def test_the_library_alone_prints_nothing():
    """Without configure(), a warning of a foodvision logger is not printed (NullHandler, no lastResort)."""
    code = "import logging, foodvision; logging.getLogger('foodvision.x').warning('should stay silent')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "should stay silent" not in r.stderr, r.stderr


def test_every_module_logs_under_its_own_name():
    """Loggers in src are ``logging.getLogger(__name__)``; handlers are installed by foodvision._log alone."""
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
                continue
            where = f"{path.relative_to(SRC)}:{node.lineno}"
            if node.func.attr == "getLogger" and path.name != "_log.py":    # _log sets up the tree
                arg = node.args[0] if node.args else None
                ok = isinstance(arg, ast.Name) and arg.id in ("__name__", "LOGGER_NAME")
                if not ok:
                    bad.append(f"{where}: getLogger({ast.unparse(arg) if arg else ''})")
            elif node.func.attr == "basicConfig" or (node.func.attr == "addHandler" and path.name not in
                                                      ("_log.py", "__init__.py")):
                bad.append(f"{where}: {node.func.attr}() outside foodvision._log")
    assert not bad, "use logging.getLogger(__name__) and leave handlers to foodvision._log:\n" + "\n".join(bad)
