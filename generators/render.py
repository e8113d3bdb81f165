"""``show``: pictures of samples (body, keypoints, surface points, queries coloured by SDF, and
what one observation profile's cameras saw of the body)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generators.errors import UserError


def require_dataset(root: Path) -> Path:
    """``root`` if it is a dataset directory, else a :class:`UserError` saying what to pass."""
    root = Path(root)
    if not (root / "manifest.parquet").exists():
        raise UserError(f"{root} is not a dataset directory (no manifest.parquet); pass DIR/<dataset>/<version>")
    return root


def load_sample(root: Path, sample_id: str) -> dict[str, np.ndarray]:
    """All stored arrays of one sample (and ``faces`` when its mesh is stored)."""
    import pyarrow.parquet as pq

    manifest = pq.read_table(root / "manifest.parquet", columns=["sample_id", "shard", "row"]).to_pydict()
    try:
        i = manifest["sample_id"].index(sample_id)
    except ValueError:
        raise UserError(f"no sample {sample_id!r} in {root}; sample ids are in manifest.parquet") from None
    with np.load(root / "shards" / f"{manifest['shard'][i]}.npz") as z:
        sample = {k: z[k][manifest["row"][i]] for k in z.files}
    if "vertices" in sample:
        sample["faces"] = np.load(root / "faces.npy")
    return sample


def default_samples(root: Path, count: int = 3) -> list[str]:
    """The first variant-0 samples of the test split (or of any split if it is empty)."""
    import pyarrow.parquet as pq

    m = pq.read_table(require_dataset(root) / "manifest.parquet", columns=["sample_id", "split", "shape_variant"]).to_pydict()
    ids = [s for s, sp, v in zip(m["sample_id"], m["split"], m["shape_variant"]) if sp == "test" and v == 0]
    return (ids or m["sample_id"])[:count]


def default_observation(card: dict) -> str | None:
    """The camera profile ``show`` draws when none is named, from the dataset ``card``: ``tof-2``
    if stored, else the first stored camera profile (``None`` for a dataset of ``ideal`` alone)."""
    stored = [p for p in card["config"].get("observations", []) if p != "ideal"]
    return "tof-2" if "tof-2" in stored else (stored[0] if stored else None)


def frustum_lines(pose: np.ndarray, camera: dict, depth: float) -> list[np.ndarray]:
    """The edges ``(2, 3)`` of a camera's view pyramid cut at ``depth`` m, world frame."""
    w, h = camera["width"], camera["height"]
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    local = np.stack([(corners[:, 0] - camera["cx"]) / camera["fx"] * depth,
                      (corners[:, 1] - camera["cy"]) / camera["fy"] * depth, np.full(4, depth)], axis=1)
    world = local @ pose[:3, :3].T + pose[:3, 3]
    return [np.stack([pose[:3, 3], c]) for c in world] + [np.stack([world[i], world[(i + 1) % 4]]) for i in range(4)]


def _draw_observation(ax, s: dict, profile: str, cameras: list[dict]) -> None:
    """The body, the observed points (coloured by camera distance), the estimated keypoints
    (hollow where the estimator's confidence is low) and each camera's view pyramid."""
    points, kp = s[f"{profile}/surface_points"], s[f"{profile}/keypoints"]
    confidence, poses = s[f"{profile}/keypoint_confidence"], s[f"{profile}/camera_poses"].astype(np.float64)
    if "vertices" in s:
        v = s["vertices"][::6]
        ax.scatter(v[:, 0], v[:, 1], v[:, 2], s=0.2, c="0.8")
    distance = np.linalg.norm(points - poses[0, :3, 3], axis=1)
    ax.scatter(points[:, 0], points[:, 1], points[:, 2], s=0.6, c=distance, cmap="viridis")
    sure = confidence == 1.0
    ax.scatter(kp[sure, 0], kp[sure, 1], kp[sure, 2], s=12, c="crimson", depthshade=False)
    ax.scatter(kp[~sure, 0], kp[~sure, 1], kp[~sure, 2], s=14, facecolors="none", edgecolors="crimson", depthshade=False)
    for pose, camera in zip(poses, cameras):
        to_body = np.linalg.norm(points.mean(0) - pose[:3, 3])
        for edge in frustum_lines(pose, camera, to_body):
            ax.plot(edge[:, 0], edge[:, 1], edge[:, 2], c="tab:blue", lw=0.6)
    scene = np.concatenate([points, poses[:, :3, 3]])
    lo, hi = scene.min(0), scene.max(0)
    half = (hi - lo).max() / 2 + 0.2
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), (lo + hi) / 2):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=25, azim=-60)
    ax.tick_params(labelsize=5)
    missing = int((confidence == 0).sum())
    ax.set_title(f"{profile}: {len(cameras)} camera(s), {len(points)} observed points\n"
                 f"estimated keypoints ({int((~sure).sum())} low confidence, {missing} missing)", fontsize=7)


def render_samples(root: Path, sample_ids: list[str], out: Path, observation: str | None = None) -> Path:
    """Per sample, like the paper's Fig. 2: the body with its 32 keypoints and 2,048 surface
    points, and the query points coloured by signed distance; then, for a camera profile
    (``observation``, default :func:`default_observation`), what its cameras saw: the view
    pyramids, the observed points over the body and the estimated keypoints."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    root = require_dataset(root)
    card = json.loads((root / "dataset.json").read_text())
    observation = observation or default_observation(card)
    if observation == "ideal":
        observation = None
    if observation and observation not in card["config"].get("observations", []):
        raise UserError(f"{root} holds no observation {observation!r}; it holds: "
                        f"{', '.join(card['config'].get('observations', ['ideal']))}")
    cols = 3 if observation else 2
    fig = plt.figure(figsize=(4 * cols, 4.2 * len(sample_ids)))
    for k, sid in enumerate(sample_ids):
        s = load_sample(root, sid)
        centre = s["surface_points"].mean(0)
        if observation:
            _draw_observation(fig.add_subplot(len(sample_ids), cols, cols * k + 3, projection="3d"), s, observation,
                              card["observations"][observation]["cameras"])
        body_ax = fig.add_subplot(len(sample_ids), cols, cols * k + 1, projection="3d")
        if "vertices" in s:
            mesh = Poly3DCollection(s["vertices"][s["faces"]], facecolor=(0.8, 0.8, 0.85, 0.35), edgecolor="none")
            body_ax.add_collection3d(mesh)
        p = s["surface_points"]
        body_ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.5, c="0.35")
        kp = s["keypoints"]
        body_ax.scatter(kp[:, 0], kp[:, 1], kp[:, 2], s=12, c="crimson", depthshade=False)
        body_ax.set_title(f"{sid}\nbody, 32 keypoints, {len(p)} surface points", fontsize=7)
        q_ax = fig.add_subplot(len(sample_ids), cols, cols * k + 2, projection="3d")
        q, d = s["query_points"], s["sdf"]
        near = np.abs(d) < 0.25
        sc = q_ax.scatter(q[near, 0], q[near, 1], q[near, 2], s=1, c=np.clip(d[near], -0.1, 0.1), cmap="coolwarm",
                          vmin=-0.1, vmax=0.1)
        fig.colorbar(sc, ax=q_ax, shrink=0.6, label="SDF (m), + outside")
        q_ax.set_title(f"{int(near.sum())} of {len(q)} queries with |SDF| < 0.25 m", fontsize=7)
        for ax in (body_ax, q_ax):
            frame_axes(ax, centre)
    return save_figure(fig, out)


def render_retarget(source_joints: np.ndarray, vertices: np.ndarray, keypoints: np.ndarray, frames: list[int],
                    title: str, out: Path) -> Path:
    """A check of the retargeting: per frame, the source skeleton (SMPL-H body joints on the
    mocap skeleton, ``(F, 22, 3)`` world metres) beside the posed body (``vertices (F, V, 3)``,
    ``keypoints (F, 32, 3)``), both drawn from the same viewpoint and centred on the pelvis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from generators.motion.skeleton import SMPLH_PARENTS

    fig = plt.figure(figsize=(8, 4.2 * len(frames)))
    for k, frame in enumerate(frames):
        for col, (name, joints) in enumerate((("source skeleton", source_joints[k]), ("retargeted body", keypoints[k]))):
            ax = fig.add_subplot(len(frames), 2, 2 * k + col + 1, projection="3d")
            if col == 1:
                v = vertices[k][::4]
                ax.scatter(v[:, 0], v[:, 1], v[:, 2], s=0.3, c="0.6")
            for j, parent in enumerate(SMPLH_PARENTS[:22]):
                if parent >= 0:
                    seg = joints[[parent, j]]
                    ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], c="crimson", lw=1.5)
            frame_axes(ax, joints[0])
            ax.set_title(f"{title} frame {frame}: {name}", fontsize=7)
    return save_figure(fig, out)


def frame_axes(ax, centre: np.ndarray) -> None:
    """A 2 m cube around ``centre``, equal aspect, the shared viewpoint."""
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - 1.0, c + 1.0)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=10, azim=-60)
    ax.tick_params(labelsize=5)


def save_figure(fig, out: Path) -> Path:
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
