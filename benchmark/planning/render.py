"""A picture of executed runs: snapshots of the robot and the person along the way."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmark.planning.execute import SceneOutcome
from benchmark.planning.robot import flange_positions, forward_kinematics
from benchmark.planning.scene import CONTROL_HZ, Scene
from generators.render import save_figure


def render_runs(scene: Scene, outcomes: dict[str, SceneOutcome], out: Path, snapshots: int = 6) -> Path:
    """A PNG, one strip per method: ``snapshots`` moments of its executed path, each with the
    person shown then (grey points), the arm (joint axes joined, blue), the flange's trace so
    far (orange), the start and goal flange positions (green, red)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ends = flange_positions(np.stack([scene.start, scene.goal]), scene.base)
    fig = plt.figure(figsize=(3.0 * snapshots, 3.4 * len(outcomes)))
    for row, (method, outcome) in enumerate(outcomes.items()):
        q = outcome.executed if outcome.executed is not None else scene.start[None]
        trace = flange_positions(q, scene.base)
        steps = np.round(np.linspace(0, len(q) - 1, snapshots)).astype(int)
        for k, step in enumerate(steps):
            ax = fig.add_subplot(len(outcomes), snapshots, row * snapshots + k + 1, projection="3d")
            v = scene.person.vertices[scene.person.frame_at(step)][::6]
            ax.scatter(v[:, 0], v[:, 1], v[:, 2], s=0.2, c="0.55")
            joints = forward_kinematics(q[step], scene.base)[0, :, :3, 3]
            ax.plot(joints[:, 0], joints[:, 1], joints[:, 2], c="tab:blue", lw=3)
            ax.plot(trace[:step + 1, 0], trace[:step + 1, 1], trace[:step + 1, 2], c="tab:orange", lw=1)
            ax.scatter(*ends[0], c="tab:green", s=12)
            ax.scatter(*ends[1], c="tab:red", s=12)
            ax.set_xlim(-0.5, 1.1)
            ax.set_ylim(-0.8, 0.8)
            ax.set_zlim(0.4, 2.0)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=25, azim=-135)
            ax.tick_params(labelsize=5)
            title = f"t = {step / CONTROL_HZ:.1f} s"
            if k == 0:
                title = (f"{method}: {outcome.status}, {outcome.collision_steps} colliding steps, "
                         f"{outcome.replans} replans\n{title}")
            ax.set_title(title, fontsize=7, loc="left" if k == 0 else "center")
    fig.suptitle(f"scene {scene.index} ({scene.person.sequence_id})", fontsize=9)
    return save_figure(fig, out)
