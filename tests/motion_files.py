"""AMASS-format motion files written by tests (no AMASS data: random poses of an upright body)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def amass_file(path: Path, frames: int, seed: int, gender=b"female", **extra) -> np.ndarray:
    """An AMASS-format motion file: an upright body (root R_x(+90 deg)) with small random joint
    rotations, the real files' quirks (bytes gender, a not-quite-120 frame rate, extra keys)."""
    g = np.random.default_rng(seed)
    poses = g.normal(0, 0.15, size=(frames, 156))
    poses[:, :3] = [np.pi / 2, 0, 0]
    np.savez(path, poses=poses, trans=g.normal(0, 0.05, size=(frames, 3)) + [0, 0, 0.9], betas=g.normal(size=16),
             gender=np.array(gender), mocap_framerate=np.array(120.00004577636719), dmpls=np.zeros((frames, 8)),
             **extra)
    return poses
