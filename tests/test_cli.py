import subprocess
import sys

from click.testing import CliRunner

from foodvision.cli import main


def test_help_lists_groups():
    r = CliRunner().invoke(main, ["--help"])
    assert r.exit_code == 0
    for g in ("calib", "rig", "texture", "walnut", "audit", "demo"):
        assert g in r.output


def test_python_dash_m():
    r = subprocess.run([sys.executable, "-m", "foodvision", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and "foodvision" in r.stdout
