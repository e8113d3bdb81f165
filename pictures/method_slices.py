"""The leaderboard's picture of each method's field: one frontal SDF slice through the pelvis of
one test body, as the method predicted it from what its record's observation profile saw.

No method runs here: ``evaluate`` asks every method the slice's grid (:func:`slice_probe`) and
stores the answers with its predictions (``slice_pred``, hashed with them); the leaderboard
draws from those. One panel per method of a board table (one observation profile), beside the
ground truth; the true zero level set is dashed on every panel, and each title gives the mean
error within 0.1 m of the body on that slice. Methods whose record scores the ground truth
itself (MAE under :data:`SAME_AS_TRUTH`: the exact engines ``exact-gt``, ``trimesh-gt``) are
named on the ground-truth panel instead of drawn again.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from benchmark.evaluate import Probe
from dataset.reader import Dataset
from pictures.samples import default_samples, draw_slice, save_figure, truth_slices

SPACING = 0.005        # m, evaluate's grid: coarser than show's, as every method of the board draws one
SAME_AS_TRUTH = 1e-4   # m: a record's MAE below this is the ground truth's field
PLANE = "frontal"


def records_to_draw(records: list[dict]) -> list[dict]:
    """One record per method name (its first), in board order."""
    chosen: dict[str, dict] = {}
    for r in records:
        chosen.setdefault(r["method"]["name"], r)
    return list(chosen.values())


def slice_probe(dataset: Dataset, profile: str, spacing: float = SPACING) -> Probe:
    """The slice every method of an ``evaluate`` run is also asked: the frontal plane through the
    first test body (:func:`pictures.samples.default_samples`), observed under ``profile``, on a
    grid of ``spacing`` m (the leaderboard draws it at the spacing its records were asked at)."""
    sid = default_samples(dataset, 1)[0]
    truth = truth_slices(dataset.sample(sid), dataset.faces, spacing, planes=(PLANE,))[0]
    observed = dataset.sample(sid, profile)
    return Probe(observation=lambda inputs: dataset.observation(observed, inputs),
                 points=truth.plane.points().astype(np.float32),
                 info={"sample_id": sid, "plane": PLANE, "spacing": spacing, "shape": list(truth.plane.shape)})


def method_slices(records: list[dict], answers: dict[int, np.ndarray], dataset: Dataset, out: Path,
                  log=lambda _: None) -> str | None:
    """Draw :func:`records_to_draw`'s methods from their stored slice answers (``answers[id(record)]``)
    on the ground truth of ``dataset`` to ``out`` (PNG); the file name, or ``None`` if none could be drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sid = default_samples(dataset, 1)[0]
    to_draw = records_to_draw(records)
    spacing = next((r["slice"]["spacing"] for r in to_draw if r.get("slice")), SPACING)
    truth = truth_slices(dataset.sample(sid), dataset.faces, spacing, planes=(PLANE,))[0]
    drawn = []
    exact = [r["method"]["name"] for r in to_draw if r["metrics"]["overall"]["mae"] < SAME_AS_TRUTH]
    for record in (r for r in to_draw if r["method"]["name"] not in exact):
        info, stored = record.get("slice"), answers.get(id(record))
        if stored is None or info is None:
            log(f"slice of {record['method']['name']} not drawn: its record stores no slice answers")
            continue
        if info.get("sample_id") != sid or stored.size != truth.sdf.size or info.get("spacing") != spacing:
            log(f"slice of {record['method']['name']} not drawn: its stored slice is not this dataset's {sid} "
                f"at {1000 * spacing:g} mm")
            continue
        field = dataclasses.replace(truth, prediction=stored.astype(np.float64).reshape(truth.plane.shape))
        drawn.append((record["method"]["name"], record["dataset"]["observation"], field))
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
