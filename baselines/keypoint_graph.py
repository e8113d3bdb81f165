"""Keypoint steps as torch graphs, for the exports (TorchScript and ONNX): what
:mod:`baselines.geometry` does in numpy, in a form both can hold (no Python globals, no data-
dependent Python branches)."""

from __future__ import annotations

from typing import List

import torch


def fill_missing(keypoints: torch.Tensor, parents: List[int], pelvis: int) -> torch.Tensor:
    """:func:`baselines.geometry.fill_missing_keypoints` as a graph: ``keypoints (32, 3)`` with
    each missing (NaN) joint at its nearest present ancestor (``parents``: each joint's parent
    keypoint, parents before their children), a missing ``pelvis`` at the mean of the present
    joints, and NaN everywhere when none is present (there is nothing to place a body by)."""
    present = torch.isfinite(keypoints).all(dim=1)
    known = torch.where(present[:, None], keypoints, torch.zeros_like(keypoints))
    mean = known.sum(dim=0) / present.sum().to(keypoints.dtype)
    filled = [torch.where(present[pelvis], keypoints[pelvis], mean)]
    for i in range(1, len(parents)):
        filled.append(torch.where(present[i], keypoints[i], filled[parents[i]]))
    return torch.stack(filled)
