"""Fixtures of the camera-stack tests: pylon's emulated camera (pypylon's wheel) and a small sorter model."""

import os

import pytest

os.environ.setdefault("PYLON_CAMEMU", "2")
pylon = pytest.importorskip("pypylon.pylon") if not os.environ.get("CI") else __import__("pypylon.pylon")


@pytest.fixture(scope="session")
def model():
    from foodvision.sorter.training import train_default_model

    return train_default_model(n_fragments=120, seed=0)
