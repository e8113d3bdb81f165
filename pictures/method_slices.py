"""The leaderboard's picture of each method's field: one frontal SDF slice through the pelvis of
one test body, as the method predicts it from what its record's observation profile saw.

One panel per method of a board table (one observation profile), beside the ground truth;
the true zero level set is dashed on every panel, and each title gives the mean error within 0.1 m of the body on that slice. Methods whose
record scores the ground truth itself (MAE under :data:`SAME_AS_TRUTH`: the exact engines
``exact-gt``, ``trimesh-gt``) are named on the ground-truth panel instead of drawn again.
"""

from __future__ import annotations

from pathlib import Path

from baselines.registry import make_method
from core.errors import UserError
from dataset.reader import Dataset
from pictures.samples import default_samples, draw_slice, predicted, save_figure, truth_slices

SPACING = 0.005        # m: coarser than show's, as every method of the board draws one
SAME_AS_TRUTH = 1e-4   # m: a record's MAE below this is the ground truth's field


def records_to_draw(records: list[dict]) -> list[dict]:
    """One record per method name (its first), in board order."""
    chosen: dict[str, dict] = {}
    for r in records:
        chosen.setdefault(r["method"]["name"], r)
    return list(chosen.values())


def _method_of(record: dict):
    params = {k: str(v) for k, v in record["method"]["params"].items() if v is not None}
    return make_method(record["method"]["name"], params)


def method_slices(records: list[dict], dataset: Dataset, out: Path, log=lambda _: None) -> str | None:
    """Draw :func:`records_to_draw`'s methods on one test sample of ``dataset`` to ``out`` (PNG);
    the file name, or ``None`` if no method could be drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sid = default_samples(dataset, 1)[0]
    truth = truth_slices(dataset.sample(sid), dataset.faces, SPACING, planes=("frontal",))[0]
    drawn = []
    to_draw = records_to_draw(records)
    exact = [r["method"]["name"] for r in to_draw if r["metrics"]["overall"]["mae"] < SAME_AS_TRUTH]
    for record in (r for r in to_draw if r["method"]["name"] not in exact):
        profile = record["dataset"]["observation"]
        try:
            method = _method_of(record)
            state = method.prepare(dataset.observation(dataset.sample(sid, profile), method.inputs))
            field = predicted(truth, method, state)
        except (UserError, ValueError, RuntimeError) as exc:
            log(f"slice of {record['method']['name']} not drawn: {exc}")
            continue
        drawn.append((record["method"]["name"], profile, field))
    if not drawn:
        return None
    cols = min(5, len(drawn) + 1)
    rows = -(-(len(drawn) + 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 4.6 * rows), squeeze=False)
    for ax in axes.flat[len(drawn) + 1:]:
        ax.axis("off")
    same = f" = {', '.join(exact)}" if exact else ""
    draw_slice(axes.flat[0], fig, truth.plane, truth.sdf, f"{sid}\nground truth{same}, frontal slice")
    for ax, (name, profile, field) in zip(axes.flat[1:], drawn):
        mae = field.near_body_mae()
        draw_slice(ax, fig, field.plane, field.prediction, f"{name} ({profile})\nMAE {1000 * mae:.1f} mm "
                   "within 0.1 m", truth=field.sdf)
    return save_figure(fig, out).name


def dataset_of(records: list[dict], by_hash: dict[str, Path]) -> Dataset | None:
    """The dataset the records were scored on, if it was given."""
    root = by_hash.get(records[0]["dataset"]["content_hash"]) if records else None
    return Dataset(root) if root is not None else None

