"""Test-suite configuration shared by every subsystem."""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

# Tests run with --import-mode=importlib (test files of different subsystems may
# share a basename).  So that tests can `from tolerances import TOL` and import
# their folder's helper modules (uniquely named across folders), put the tests
# folder first on sys.path and every subfolder after it.
_TESTS = Path(__file__).parent
sys.path.insert(0, str(_TESTS))
for _sub in sorted(p for p in _TESTS.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))):
    if str(_sub) not in sys.path:
        sys.path.insert(1, str(_sub))

#: Reference data of the suite (Willson's Tsai data, the rotated Brodatz tiles), shipped in
#: tests/data with their sources and licences (tests/data/README.md).
DATA = _TESTS / "data"

# Audit logs and model files are signed (foodvision.io.signing): the suite signs with a test key of its own
# (created on first use, kept in the system's temporary folder so that models cached between test runs stay
# trusted), never with the user's ~/.config/foodvision/signing.key.  Subprocesses started by tests inherit it.
import os  # noqa: E402
import tempfile  # noqa: E402

os.environ["FOODVISION_KEY"] = str(Path(tempfile.gettempdir()) / f"foodvision-test-key-{os.getuid()}" / "signing.key")

import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _child_baseline():
    """Tests that check for leftover processes (``procs.children``) ignore the children that already
    ran when they started (another test's reusable workers in the same pytest worker)."""
    import procs

    procs.mark_baseline()
    yield
