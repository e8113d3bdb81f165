"""``python cli.py bench NAME``: profilers that time one part of the suite side by side with
what it is compared to, print their tables, and return the JSON payload to keep.

Each module has ``run(options, log) -> dict``: it prints through ``log`` as it measures and
returns what ``--out`` writes. ``gt``: our exact ground truth against trimesh; ``generate``:
generation throughput per executor and stage; ``sensors``: the sensor model against its
specification; ``posefilm`` and ``skelshell``: each model's time per stage.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BenchOptions:
    """What ``bench`` was asked: ``sizes`` query counts, ``seed``; for the model profilers the
    dataset ``data`` (its test frame 0 is timed), ``checkpoint`` (a path or a shipped name;
    ``None``: the shipped default), ``observation``, ``precision`` and ``device``; for
    ``generate`` the ``sequences`` x ``frames_per_sequence`` dataset, ``workers`` and whether to
    include the Dask run; ``peers``: ``gt`` against every peer engine."""

    sizes: tuple[int, ...] = (1000, 5000, 20000, 50000)
    seed: int = 0
    data: str | None = None
    checkpoint: str | None = None
    observation: str = "ideal"
    precision: str = "fp32"
    device: str = "cpu"
    sequences: int = 20
    frames_per_sequence: int = 2
    workers: int = 2
    dask: bool = True
    peers: bool = False
