"""The walnut generator's configuration is an immutable value, like the other configurations."""

import dataclasses

import pytest

from foodvision.sim.walnut import DEFAULT_COUNTS, GeneratorConfig, generate_fragments


def test_generator_config_is_frozen_and_replace_derives_a_variant():
    base = GeneratorConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        base.mm_per_px = 0.1
    small = dataclasses.replace(base, counts={"light_meat": 1, "dark_meat": 0, "shell_inner": 0, "shell_outer": 1},
                                difficulty=0.5)
    assert base.counts == DEFAULT_COUNTS and base.difficulty == 1.0
    assert small.difficulty == 0.5 and small.to_dict()["counts"]["shell_outer"] == 1
    assert [sub for _, sub, *_ in generate_fragments(0, small)] == ["light_meat", "shell_outer"]


def test_default_counts_are_not_shared_between_configs():
    a, b = GeneratorConfig(), GeneratorConfig()
    assert a.counts == b.counts and a.counts is not b.counts and a.counts is not DEFAULT_COUNTS
