"""The rotated Brodatz tiles of tests/data, for the texture tests (import the fixtures)."""

import csv

import numpy as np
import pytest
import tifffile
from conftest import DATA

BRODATZ = DATA / "brodatz_rotated"


def load_brodatz():
    """(images, classes, angles) of all tiles listed in labels.csv."""
    images, classes, angles = [], [], []
    with open(BRODATZ / "labels.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            images.append(np.asarray(tifffile.imread(BRODATZ / row["path"])))
            classes.append(row["class"])
            angles.append(int(row["angle_deg"]))
    return images, np.array(classes), np.array(angles)


@pytest.fixture(scope="session")
def brodatz():
    return load_brodatz()


@pytest.fixture(scope="session")
def brodatz_tile(brodatz):
    images, _, _ = brodatz
    return images[0]
