"""Shared fixtures: the real Anny body and one small real dataset, each built once per run
(``pytest -n 2`` runs the tests in two processes: the first to need one builds it under a lock,
the other waits and reads it)."""

from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path

import pytest

from generators.plan import GenerateConfig

# 9 procedural clips by 3 subjects: split by subject, one subject (3 sequences) in each split.
SMALL = dict(sequences=9, frames_per_sequence=1, queries=600, shard_size=4, split_ratios=(0.6, 0.2, 0.2))


@contextmanager
def once_per_run(tmp_path_factory, name: str):
    """A folder ``name`` shared by every process of this test run (pytest-xdist's workers
    included), held under a lock while the caller fills it."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent                          # the run's folder, above each worker's
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield root / name


@pytest.fixture(scope="session")
def anny_body(tmp_path_factory):
    from generators.bodies import load_body_model

    with once_per_run(tmp_path_factory, "anny"):    # the first load builds Anny's model cache: one process at a time
        return load_body_model("anny")


@pytest.fixture(scope="session")
def small_config() -> GenerateConfig:
    return GenerateConfig(**SMALL)


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory, small_config) -> Path:
    """A real dataset generated with one worker (read-only for the tests that use it), once per run."""
    from generators.pipeline import generate

    with once_per_run(tmp_path_factory, "ds1") as folder:
        made = sorted(folder.glob("*/*/dataset.json"))             # another process of this run made it
        return made[0].parent if made else generate(small_config, folder, workers=1, progress=False).path
