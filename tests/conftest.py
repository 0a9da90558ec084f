"""Test-suite configuration shared by every subsystem."""

import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

# so that tests can `from tolerances import TOL`
sys.path.insert(0, str(Path(__file__).parent))

# the shared reference data (sibling of the repository checkout)
SHARED = Path(os.environ.get("FOODVISION_SHARED", Path(__file__).resolve().parents[2] / "shared"))
