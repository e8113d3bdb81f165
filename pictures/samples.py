"""``show``: pictures of samples, the way people in this field look at a body and its field.

Per sample, two rows: the posed body as a shaded mesh seen from the front, then from its
right, each beside an SDF slice through the pelvis in that view's plane (frontal, sagittal;
:mod:`pictures.slices`): colour by signed distance, the zero level set drawn as a contour,
the keypoints near the plane and the observed points on it overlaid. With a method
(``show --method NAME``) each row goes on with the method's prediction on the same slice and
its error (prediction - ground truth), as in the paper's Figure 2.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.errors import UserError
from dataset.reader import Dataset
from generators.ground_truth import MeshSDF
from generators.motion.skeleton import SMPLH_PARENTS
from pictures.slices import SlicePlane, slice_plane, zero_contours

SDF_RANGE = 0.25       # m: the colour scale of the distance slices
ERROR_RANGE = 0.05     # m: the colour scale of the error slices
NEAR_PLANE = 0.01      # m: observed points this close to a slice are drawn on it
KEYPOINT_NEAR = 0.12   # m: keypoints this close to a slice are drawn on it


def default_samples(dataset: Dataset, count: int = 3) -> list[str]:
    """``count`` variant-0 samples of the test split (of any split if it is empty), each of a
    subject and a motion not shown yet where the split has them (then of a new motion, then of a
    new subject, then any), in stored order: a first picture shows how people and motions differ."""
    rows = dataset.manifest()
    test = rows[(rows["split"] == "test") & (rows["shape_variant"] == 0)]
    rows = test if len(test) else rows[rows["shape_variant"] == 0]
    picked: list = []
    for new in (("subject", "motion"), ("motion",), ("subject",), ()):     # what a pick must not share with the others
        for r in rows.itertuples():
            if len(picked) < count and r not in picked and all(
                    getattr(r, key) not in {getattr(p, key) for p in picked} for key in new):
                picked.append(r)
    return [r.sample_id for r in picked]


def default_observation(card: dict) -> str:
    """The profile whose observation ``show`` overlays when none is named: ``tof-2`` if stored,
    else the first stored camera profile, else ``ideal``."""
    stored = [p for p in card["config"].get("observations", []) if p != "ideal"]
    return "tof-2" if "tof-2" in stored else (stored[0] if stored else "ideal")


@dataclass(frozen=True)
class SliceField:
    """One slice: its plane, the ground truth ``sdf (H, W)`` and a method's ``prediction (H, W)``
    (``None`` without one), metres."""

    plane: SlicePlane
    sdf: np.ndarray
    prediction: np.ndarray | None = None

    def near_body_mae(self, within: float = 0.1) -> float:
        """Mean |prediction - sdf| where the ground truth is within ``within`` m of the surface."""
        near = np.abs(self.sdf) < within
        return float(np.abs(self.prediction[near] - self.sdf[near]).mean())


def truth_slices(sample: dict, faces: np.ndarray, spacing: float = 0.0025,
                 planes: tuple[str, ...] = ("frontal", "sagittal")) -> list[SliceField]:
    """The ground truth on each plane through ``sample``'s pelvis (the planes follow its
    keypoints: pass the ``ideal`` sample, whose keypoints are exact)."""
    if "vertices" not in sample:
        raise UserError(f"sample {sample['sample_id']} is in split {sample['split']!r}, which stores no mesh; "
                        "show a val or test sample (or generate with --train-vertices)")
    truth = MeshSDF(sample["vertices"], faces)
    out = []
    for name in planes:
        plane = slice_plane(name, sample["keypoints"], sample["vertices"], spacing)
        out.append(SliceField(plane, truth(plane.points()).reshape(plane.shape)))
    return out


def predicted(field: SliceField, method, state) -> SliceField:
    """``field`` with ``method``'s prediction (from its prepared ``state``) on the same grid."""
    points = field.plane.points().astype(np.float32)
    prediction = np.asarray(method.query(state, points), np.float64).reshape(field.plane.shape)
    return dataclasses.replace(field, prediction=prediction)


def draw_mesh(ax, vertices: np.ndarray, faces: np.ndarray, plane: SlicePlane, title: str) -> None:
    """The closed mesh shaded (Lambert, a light over the viewer's left shoulder), seen along
    the plane's normal (orthographic, painter's order, back faces culled) in its (u, v) frame."""
    from matplotlib.collections import PolyCollection

    tri = vertices[faces].astype(np.float64)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    view = plane.normal
    front = normals @ view > 0
    u, v, depth = plane.project(tri[front].reshape(-1, 3))
    polygons = np.stack([u, v], axis=1).reshape(-1, 3, 2)
    order = np.argsort(depth.reshape(-1, 3).mean(1))
    light = view + 0.5 * plane.v_axis - 0.4 * plane.u_axis
    light /= np.linalg.norm(light)
    shade = 0.25 + 0.75 * np.clip(normals[front] @ light, 0, 1)
    colours = np.outer(shade, [0.86, 0.78, 0.72])
    ax.add_collection(PolyCollection(polygons[order], facecolors=colours[order], edgecolors="none"))
    ax.set_xlim(plane.u[0], plane.u[-1])
    ax.set_ylim(plane.v[0], plane.v[-1])
    _frame(ax, title)


def _frame(ax, title: str) -> None:
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=7)
    ax.tick_params(labelsize=5)


def _overlay(ax, plane: SlicePlane, keypoints: np.ndarray, confidence: np.ndarray, points: np.ndarray | None,
             near_only: bool) -> None:
    """Keypoints (crimson; hollow where the estimator is unsure) and observed points (black)
    in the plane's frame; on a slice only those near it."""
    present = np.isfinite(keypoints).all(1)
    ku, kv, koff = plane.project(np.where(present[:, None], keypoints, 0.0))
    show = present & ((np.abs(koff) < KEYPOINT_NEAR) if near_only else True) & _on_grid(plane, ku, kv)
    sure = confidence == 1.0
    ax.scatter(ku[show & sure], kv[show & sure], s=7, c="crimson", zorder=3)
    ax.scatter(ku[show & ~sure], kv[show & ~sure], s=9, facecolors="none", edgecolors="crimson", lw=0.7, zorder=3)
    if points is not None:
        pu, pv, poff = plane.project(points)
        keep = (np.abs(poff) < NEAR_PLANE if near_only else np.ones(len(pu), bool)) & _on_grid(plane, pu, pv)
        ax.scatter(pu[keep], pv[keep], s=0.8 if near_only else 0.3, c="k", zorder=3, linewidths=0)
    ax.set_xlim(plane.u[0], plane.u[-1])      # the axes stay on the body, whatever a stray point says
    ax.set_ylim(plane.v[0], plane.v[-1])


def _on_grid(plane: SlicePlane, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Which of the in-plane coordinates ``u``, ``v`` lie on the plane's grid (the body grown by its margin)."""
    return (u >= plane.u[0]) & (u <= plane.u[-1]) & (v >= plane.v[0]) & (v <= plane.v[-1])


def _colorbar(fig, image, ax, label: str) -> None:
    bar = fig.colorbar(image, ax=ax, shrink=0.7)
    bar.set_label(label, fontsize=6)
    bar.ax.tick_params(labelsize=5)


def _contour(ax, plane: SlicePlane, field: np.ndarray, **style) -> None:
    for line in zero_contours(plane, field):
        u, v, _ = plane.project(line)
        ax.plot(u, v, **style)


def draw_slice(ax, fig, plane: SlicePlane, field: np.ndarray, title: str, truth: np.ndarray | None = None) -> None:
    """``field (H, W)`` on ``plane`` coloured by signed distance (blue inside, red outside), its
    zero level set in black and, for a prediction, the ground truth's (``truth``) dashed."""
    extent = (plane.u[0], plane.u[-1], plane.v[0], plane.v[-1])
    image = ax.imshow(field, origin="lower", extent=extent, cmap="RdBu_r", vmin=-SDF_RANGE, vmax=SDF_RANGE,
                      interpolation="nearest")
    ax.contour(plane.u, plane.v, field, levels=[-0.1, -0.05, 0.05, 0.1, 0.2], colors="0.35", linewidths=0.3)
    if truth is not None:
        _contour(ax, plane, truth, c="lime", lw=0.8, ls="--")
    _contour(ax, plane, field, c="k", lw=0.9)
    _colorbar(fig, image, ax, "SDF (m), + outside")
    _frame(ax, title)


def draw_error(ax, fig, plane: SlicePlane, error: np.ndarray, truth: np.ndarray, title: str) -> None:
    """Prediction - ground truth on ``plane`` (purple: predicted too close / inside, orange: too
    far), with the true zero level set."""
    extent = (plane.u[0], plane.u[-1], plane.v[0], plane.v[-1])
    image = ax.imshow(error, origin="lower", extent=extent, cmap="PuOr_r", vmin=-ERROR_RANGE, vmax=ERROR_RANGE,
                      interpolation="nearest")
    _contour(ax, plane, truth, c="k", lw=0.8)
    _colorbar(fig, image, ax, "prediction - truth (m)")
    _frame(ax, title)


def render_samples(dataset: Dataset, sample_ids: list[str], out: Path, observation: str | None = None,
                   method=None, method_name: str | None = None, spacing: float = 0.0025) -> Path:
    """The picture described in the module docstring for each of ``sample_ids``, overlaid with
    what profile ``observation`` (default :func:`default_observation`) saw; with ``method`` (an
    :class:`baselines.base.SDFMethod`) its prediction from that observation and its error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    observation = observation or default_observation(dataset.card)
    cols = 4 if method is not None else 2
    fig, axes = plt.subplots(2 * len(sample_ids), cols, figsize=(3.3 * cols, 5.6 * len(sample_ids)), squeeze=False)
    for k, sid in enumerate(sample_ids):
        truth_sample = dataset.sample(sid)
        seen = dataset.sample(sid, observation)
        fields = truth_slices(truth_sample, dataset.faces, spacing)
        if method is not None:
            state = method.prepare(dataset.observation(seen, method.inputs))
            fields = [predicted(f, method, state) for f in fields]
        points = None if observation == "ideal" else seen["surface_points"]
        for row, f in enumerate(fields):
            ax = axes[2 * k + row]
            view = "front" if f.plane.name == "frontal" else "right side"
            draw_mesh(ax[0], truth_sample["vertices"], dataset.faces, f.plane,
                      f"{sid}\n{view}; {observation}: keypoints, observed points")
            _overlay(ax[0], f.plane, seen["keypoints"], seen["keypoint_confidence"], points, near_only=False)
            draw_slice(ax[1], fig, f.plane, f.sdf, f"{f.plane.name} slice through the pelvis: ground truth")
            _overlay(ax[1], f.plane, seen["keypoints"], seen["keypoint_confidence"], points, near_only=True)
            if method is not None:
                draw_slice(ax[2], fig, f.plane, f.prediction, f"{method_name} from {observation}\n"
                           "(ground-truth surface dashed)", truth=f.sdf)
                draw_error(ax[3], fig, f.plane, f.prediction - f.sdf, f.sdf,
                           f"error; MAE {1000 * f.near_body_mae():.1f} mm within 0.1 m of the body")
    return save_figure(fig, out)


def render_retarget(source_joints: np.ndarray, vertices: np.ndarray, keypoints: np.ndarray, frames: list[int],
                    title: str, out: Path) -> Path:
    """A check of the retargeting: per frame, the source skeleton (SMPL-H body joints on the
    mocap skeleton, ``(F, 22, 3)`` world metres) beside the posed body (``vertices (F, V, 3)``,
    ``keypoints (F, 32, 3)``), both drawn from the same viewpoint and centred on the pelvis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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


def save_figure(fig, out: Path, layout: bool = True) -> Path:
    """Write ``fig`` to ``out`` (PNG) and close it; ``layout``: lay it out tightly first (off where
    the caller placed artists by their drawn positions, which a new layout would move)."""
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if layout:
        fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
