"""Shared fixtures: the real Anny body (built once per session) and one small real dataset."""

from __future__ import annotations

from pathlib import Path

import pytest

from generators.plan import GenerateConfig

# 9 procedural clips by 3 subjects: split by subject, one subject (3 sequences) in each split.
SMALL = dict(sequences=9, frames_per_sequence=1, queries=600, shard_size=4, split_ratios=(0.6, 0.2, 0.2))


@pytest.fixture(scope="session")
def anny_body():
    from generators.bodies import load_body_model

    return load_body_model("anny")


@pytest.fixture(scope="session")
def small_config() -> GenerateConfig:
    return GenerateConfig(**SMALL)


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory, small_config) -> Path:
    """A real dataset generated with one worker (read-only for the tests that use it)."""
    from generators.pipeline import generate

    return generate(small_config, tmp_path_factory.mktemp("ds1"), workers=1, progress=False).path
