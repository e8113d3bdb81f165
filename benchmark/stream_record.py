"""A streaming record with its answers beside it, and its check: every figure recomputed.

``python cli.py stream`` writes each method's record (``schemas/stream_result.schema.json``)
and, beside it, ``<method>.npz``: the answers the figures come from (the test replay's answers
at the frames' queries, their spread where the method gives one, its answers at each take's
fixed points and at each frame's vacated points; the val replay's answers and spread), named
with its sha256 in the record's ``predictions``. :func:`verify_stream` reads the contiguous set
again, recomputes the harness's motion truth, and recomputes the metrics, the motion blocks,
the calibration, the separation cost and (where the parent's answers lie beside it) the paired
comparison, so that a record edited by hand, or answers swapped for others, do not verify.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from benchmark.harness.records import identity_problems, predictions_file_problems, read_predictions, write_checked
from benchmark.stream_truth import motion_truth
from benchmark.streaming import Answers, calibration_block, calibration_split, paired_block, stream_metrics
from core.files import file_name, write_npz
from core.metrics import APPROACH_SPEEDS_M_S, metric_differences, separation_cost
from dataset.streams import Stream, load_stream


def answer_arrays(test: Stream, val: Stream, answers: Answers, val_answers: Answers) -> dict[str, np.ndarray]:
    """The arrays of a record's ``.npz``: sample ids of both splits, ``test_pred``, ``test_jitter``,
    the vacated points' answers of every frame concatenated (``test_ghost``, frame ``f``'s at
    ``test_ghost_offsets[f]:test_ghost_offsets[f + 1]``), ``val_pred``, and the spreads where given."""
    ghost = [np.zeros(0, np.float32) if g is None else np.asarray(g, np.float32) for g in answers.ghost]
    out = {"test_sample_ids": np.array(test.data.sample_ids), "val_sample_ids": np.array(val.data.sample_ids),
           "test_pred": answers.pred, "test_jitter": answers.jitter,
           "test_ghost": np.concatenate(ghost) if ghost else np.zeros(0, np.float32),
           "test_ghost_offsets": np.cumsum([0] + [len(g) for g in ghost]).astype(np.int64),
           "test_ghost_given": np.array([g is not None for g in answers.ghost]), "val_pred": val_answers.pred}
    for key, a in (("test_spread", answers), ("val_spread", val_answers)):
        if a.spread is not None:
            out[key] = a.spread
    return out


def write_stream(path: Path, record: dict, arrays: dict[str, np.ndarray] | None = None) -> dict:
    """``path`` (the record, signed) and, with ``arrays``, the answers beside it (``.npz``, named
    with its sha256 in ``predictions``; without, the record's ``predictions`` stay, ``None`` for
    a method that failed). Returns the record as written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    predictions = record.get("predictions")
    if arrays is not None:
        npz = path.with_suffix(".npz")
        predictions = {"file": npz.name, "sha256": write_npz(npz, arrays)}
    return write_checked(path, {**record, "predictions": predictions}, "stream_result")


def answers_of(stored: dict, split: str) -> Answers:
    """The :class:`benchmark.streaming.Answers` of ``split`` (``test`` or ``val``) from a record's arrays."""
    if split == "val":
        return Answers(stored["val_pred"], stored.get("val_spread"), np.zeros((0, 0), np.float32), [], [], [])
    offsets, given = stored["test_ghost_offsets"], stored["test_ghost_given"]
    ghost = [stored["test_ghost"][offsets[f]:offsets[f + 1]] if given[f] else None for f in range(len(given))]
    return Answers(stored["test_pred"], stored.get("test_spread"), stored["test_jitter"], ghost, [], [])


def stream_memo():
    """``(load, truth)``: :func:`dataset.streams.load_stream` and the motion truth of a split,
    each computed once per (set, split, profile, queries, seed): the records of one run share them."""
    streams: dict[tuple, Stream] = {}
    truths: dict[tuple, object] = {}

    def load(root: Path, split: str, observation: str, queries: int, seed: int) -> Stream:
        key = (str(Path(root).resolve()), split, observation, queries, seed)
        if key not in streams:
            streams[key] = load_stream(Path(root), split, observation, queries, seed)
        return streams[key]

    def truth(root: Path, split: str, stream: Stream, seed: int):
        key = (str(Path(root).resolve()), split, seed)          # the frames and queries of every profile
        if key not in truths:
            truths[key] = motion_truth(stream, seed)
        return truths[key]
    return load, truth


OPTIONAL = ("test_spread", "val_spread")
STORED = ("test_sample_ids", "val_sample_ids", "test_pred", "test_jitter", "test_ghost", "test_ghost_offsets",
          "test_ghost_given", "val_pred")


def _stored(path: Path, record: dict) -> tuple[dict | None, list[str]]:
    """The record's answers, or what is wrong with its predictions file."""
    if not record.get("predictions"):
        return None, ["the record stores no answers to recompute its figures from (written before stream records "
                      "kept them: run python cli.py stream again)"]
    wrong = predictions_file_problems(path, record)
    if wrong:
        return None, wrong
    npz = Path(path).parent / record["predictions"]["file"]
    stored, unreadable = read_predictions(npz, STORED)
    if unreadable:
        return None, [unreadable]
    with np.load(npz) as f:
        stored.update({k: f[k] for k in OPTIONAL if k in f.files})
    return stored, []


def verify_stream(path: Path, record: dict, data_root: Path, memo=None) -> list[str]:
    """What is wrong with a finished stream record against the contiguous set in ``data_root``:
    its dataset, its answers file, its frames, and every figure recomputed (see the module).
    ``memo``: a :func:`stream_memo` shared by the records of one run."""
    load, truth_of = memo or stream_memo()
    ds = record["dataset"]
    problems = identity_problems(ds, data_root)
    stored, wrong = _stored(path, record)
    if problems or wrong:
        return problems + wrong
    seed, queries = record["protocol"]["seed"], ds["queries_per_frame"]
    test = load(data_root, ds["split"], ds["observation"], queries, seed)
    val = load(data_root, record["calibration_dataset"]["split"], ds["observation"], queries, seed)
    if list(stored["test_sample_ids"]) != test.data.sample_ids or list(stored["val_sample_ids"]) != val.data.sample_ids:
        return ["the frames in the answers are not those of the set's splits, in replay order"]
    for key, data in (("test_pred", test.data), ("val_pred", val.data)):
        if stored[key].shape != data.sdf.shape or stored[key].dtype.kind != "f":
            return [f"the answers' {key} has shape {stored[key].shape}, the set's queries {data.sdf.shape}"]
    truth = truth_of(data_root, ds["split"], test, seed)
    answers, val_answers = answers_of(stored, "test"), answers_of(stored, "val")
    if answers.jitter.shape != truth.jitter_sdf.shape or len(answers.ghost) != len(truth.ghosts) or any(
            (g is None) != (p is None or not len(p.points)) or (g is not None and len(g) != len(p.points))
            for g, p in zip(answers.ghost, truth.ghosts)):
        return ["the answers at the fixed and vacated points are not those of the set's takes"]
    recomputed = stream_metrics(answers, test, truth, seed)
    problems += metric_differences(recomputed["metrics"], record["metrics"], "metrics")
    problems += metric_differences(recomputed["motion"], record["motion"], "motion")
    calibration = calibration_block(calibration_split(val_answers, val), calibration_split(answers, test), seed)
    problems += metric_differences({k: v for k, v in calibration.items() if k != "variant"},
                                   {k: v for k, v in record["calibration"].items() if k != "variant"}, "calibration")
    if calibration["variant"] != record["calibration"]["variant"]:
        problems.append(f"calibration.variant: record {record['calibration']['variant']}, recomputed "
                        f"{calibration['variant']}")
    problems += _timing_problems(record)
    separation = {f"{v:g}": separation_cost(record["calibration"]["margin_m"], record["timing"]["latency_ms"], v)
                  for v in APPROACH_SPEEDS_M_S}
    problems += metric_differences(separation, record["separation_m"], "separation_m")
    problems += _paired_problems(path, record, answers, test, truth, seed)
    return problems


def _timing_problems(record: dict) -> list[str]:
    """Where the timing block does not follow from the runs it lists."""
    t, out = record["timing"], []
    for key in ("update", "query"):
        runs = t[key]["runs_ms"]
        if not runs or len(runs) != t[key]["runs"]:
            out.append(f"timing.{key}: {t[key]['runs']} runs, {len(runs)} listed")
            continue
        out += metric_differences({"median_ms": float(np.median(runs)), "p90_ms": float(np.percentile(runs, 90))},
                                  {k: t[key][k] for k in ("median_ms", "p90_ms")}, f"timing.{key}")
    return out + metric_differences(t["update"]["median_ms"] + t["query"]["median_ms"], t["latency_ms"],
                                    "timing.latency_ms")


def _paired_problems(path: Path, record: dict, answers: Answers, test: Stream, truth, seed: int) -> list[str]:
    """The paired comparison recomputed from the parent's answers beside the record (where it lies)."""
    paired = record.get("against_parent")
    if not paired:
        return []
    parent_path = Path(path).parent / file_name(paired["parent"])
    try:
        parent = json.loads(parent_path.read_text())
    except (OSError, ValueError):
        return [f"against_parent: the parent's record {parent_path.name} is not beside it, so the comparison cannot "
                "be recomputed"]
    stored, wrong = _stored(parent_path, parent)
    if wrong:
        return [f"against_parent: {w}" for w in wrong]
    again = paired_block(answers, answers_of(stored, "test"), paired["parent"], test, truth, seed)
    return metric_differences({k: v for k, v in again.items() if k != "parent"},
                              {k: v for k, v in paired.items() if k != "parent"}, "against_parent")
