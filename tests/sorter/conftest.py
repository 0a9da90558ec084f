"""Fixtures of the sorter tests: one small model trained on the simulated line per test run."""

import pytest


@pytest.fixture(scope="session")
def model():
    from foodvision.sorter.training import train_default_model

    # small training set: the tests check the machinery, not the accuracy
    return train_default_model(n_fragments=120, seed=0)


@pytest.fixture(scope="session")
def model_path(model, tmp_path_factory):
    p = tmp_path_factory.mktemp("model") / "m.skops"
    model.save(p)
    return p
