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
