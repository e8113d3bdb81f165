"""A picture of executed runs: snapshots of the robot and the person along the way."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmark.planning.execute import SceneOutcome
from benchmark.planning.person import CONTROL_HZ
from benchmark.planning.robot import flange_positions, forward_kinematics
from benchmark.planning.scene import Scene
from pictures.samples import save_figure


def _draw(ax, scene: Scene, q: np.ndarray, step: int, title: str) -> None:
    """The person at ``step``, the arm at ``q[step]``, the flange's trace so far, start and goal."""
    ends = flange_positions(np.stack([scene.start, scene.goal]), scene.base)
    trace = flange_positions(q[:step + 1], scene.base)
    v = scene.person.vertices[scene.person.frame_at(step)][::6]
    ax.scatter(v[:, 0], v[:, 1], v[:, 2], s=0.2, c="0.55")
    joints = forward_kinematics(q[step], scene.base)[0, :, :3, 3]
    ax.plot(joints[:, 0], joints[:, 1], joints[:, 2], c="tab:blue", lw=3)
    ax.plot(trace[:, 0], trace[:, 1], trace[:, 2], c="tab:orange", lw=1)
    ax.scatter(*ends[0], c="tab:green", s=12)
    ax.scatter(*ends[1], c="tab:red", s=12)
    ax.set_xlim(-0.5, 1.1)
    ax.set_ylim(-0.8, 0.8)
    ax.set_zlim(0.4, 2.0)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=25, azim=-135)
    ax.tick_params(labelsize=5)
    ax.set_title(title, fontsize=7)


def _executed(scene: Scene, outcome: SceneOutcome) -> np.ndarray:
    return outcome.executed if outcome.executed is not None else scene.start[None]


def _summary(method: str, outcome: SceneOutcome) -> str:
    return f"{method}: {outcome.status}, {outcome.collision_steps} colliding steps, {outcome.replans} replans"


def render_runs(scene: Scene, outcomes: dict[str, SceneOutcome], out: Path, snapshots: int = 6) -> Path:
    """The executed paths of one scene: the person (grey points), the arm (joint axes joined,
    blue), the flange's trace so far (orange), the start and goal flange positions (green,
    red). A ``.gif`` is an animation at 3 frames per simulated second, the methods side by side;
    anything else a PNG with one strip of ``snapshots`` moments per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    if out.suffix.lower() == ".gif":
        return _animate(scene, outcomes, out)
    fig = plt.figure(figsize=(3.0 * snapshots, 3.4 * len(outcomes)))
    for row, (method, outcome) in enumerate(outcomes.items()):
        q = _executed(scene, outcome)
        for k, step in enumerate(np.round(np.linspace(0, len(q) - 1, snapshots)).astype(int)):
            ax = fig.add_subplot(len(outcomes), snapshots, row * snapshots + k + 1, projection="3d")
            title = f"t = {step / CONTROL_HZ:.1f} s"
            _draw(ax, scene, q, step, f"{_summary(method, outcome)}\n{title}" if k == 0 else title)
    fig.suptitle(f"scene {scene.index} ({scene.person.sequence_id})", fontsize=9)
    return save_figure(fig, out)


def _animate(scene: Scene, outcomes: dict[str, SceneOutcome], out: Path) -> Path:
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    paths = {m: _executed(scene, o) for m, o in outcomes.items()}
    stride = int(CONTROL_HZ // 3)
    steps = range(0, max(len(q) for q in paths.values()), stride)
    fig = plt.figure(figsize=(3.2 * len(outcomes), 3.6))
    axes = [fig.add_subplot(1, len(outcomes), k + 1, projection="3d") for k in range(len(outcomes))]

    def frame(step: int):
        for ax, (method, q) in zip(axes, paths.items()):
            ax.clear()
            _draw(ax, scene, q, min(step, len(q) - 1), f"{_summary(method, outcomes[method])}\nt = {step / CONTROL_HZ:.1f} s")
        return axes

    out.parent.mkdir(parents=True, exist_ok=True)
    FuncAnimation(fig, frame, frames=list(steps)).save(out, writer=PillowWriter(fps=3))
    plt.close(fig)
    return out
