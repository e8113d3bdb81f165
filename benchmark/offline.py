"""Methods outside Python: an evaluation's inputs written out (``export-queries``), and SDF
values computed elsewhere, in any language, scored (``evaluate --predictions``).

The queries file is an uncompressed ``.npz`` (a zip of ``.npy`` files, readable without numpy:
``examples/cpp`` reads it in C++), for ``F`` frames of ``q`` queries, float32, metres, world frame:

* ``query_points (F, q, 3)``: where the SDF is asked;
* ``keypoints (F, 32, 3)`` (NaN where the estimator gave none), ``keypoint_confidence (F, 32)``,
  ``surface_points (F, S, 3)``: what the observation profile saw;
* ``camera_poses (F, C, 4, 4)`` world from camera (OpenCV axes) and ``camera_intrinsics (F, C, 8)``
  fx, fy, cx, cy (pixels), z_min, z_max (metres), width, height (pixels); ``C = 0`` under ``ideal``;
* ``sample_ids (F,)`` and ``meta (1,)`` (a JSON string: the format, the dataset's name, version,
  content hash, split and observation, the frames, queries per frame and seed that chose them).

No ground truth is in it. The predictions come back as a ``.npy`` of shape ``(F, q)`` (float32
or float64, metres, negative inside) in the file's frame and query order, or an ``.npz`` holding
it as ``pred``. The record they make is marked offline: untimed (the suite never saw the method
run) and self-reported (it cannot rerun it), and the leaderboard shows it in its own section.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from core.errors import UserError
from core.files import write_npz
from dataset.frames import EvalSet
from runtime.onnx_sdf import camera_arrays as frame_cameras

QUERIES_FORMAT = "humansdf-queries/1"


def camera_arrays(data: EvalSet) -> tuple[np.ndarray, np.ndarray]:
    """``(F, C, 4, 4)`` poses and ``(F, C, 8)`` intrinsics (:data:`runtime.onnx_sdf.INTRINSICS`) of
    every frame's cameras, as the exported graphs take them."""
    if len({len(c) for c in data.cameras}) > 1:
        raise UserError("the frames have different camera counts: the queries file holds one per profile")
    per_frame = [frame_cameras(c) for c in data.cameras]
    return np.stack([p for p, _ in per_frame]), np.stack([i for _, i in per_frame])


def queries_meta(data: EvalSet, seed: int) -> dict:
    """What chose the frames and queries of ``data``: enough to load them again."""
    return {"format": QUERIES_FORMAT, "dataset": dict(data.dataset), "frames": len(data.sample_ids),
            "queries_per_frame": int(data.query_points.shape[1]), "seed": seed}


def queries_arrays(data: EvalSet, seed: int) -> dict[str, np.ndarray]:
    """The arrays of the queries file of ``data`` (chosen with ``seed``): its inputs, no answer."""
    poses, intrinsics = camera_arrays(data)
    return {"sample_ids": np.array(data.sample_ids), "query_points": data.query_points, "keypoints": data.keypoints,
            "keypoint_confidence": data.keypoint_confidence, "surface_points": data.surface_points,
            "camera_poses": poses, "camera_intrinsics": intrinsics,
            "meta": np.array([json.dumps(queries_meta(data, seed), sort_keys=True)])}


def write_queries(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Write :func:`queries_arrays` to ``path`` (atomically); returns its sha256."""
    return write_npz(Path(path), arrays)


def read_queries_meta(path: Path) -> dict:
    """The ``meta`` of a queries file; a clear error for a missing, foreign or damaged one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"][0]))
    except FileNotFoundError:
        raise UserError(f"--queries {path} does not exist; python cli.py export-queries writes it") from None
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise UserError(f"--queries {path} is not a queries file that export-queries wrote ({exc})") from None
    if meta.get("format") != QUERIES_FORMAT:
        raise UserError(f"--queries {path}: format {meta.get('format')!r}, expected {QUERIES_FORMAT!r}")
    return meta


def read_offline_predictions(path: Path, shape: tuple[int, int]) -> tuple[np.ndarray, str]:
    """``(F, q)`` float32 predictions from ``path`` (``.npy``, or ``.npz`` holding ``pred``) and
    the file's sha256; a clear error for a missing or unreadable file, a wrong shape, or values
    that are not finite."""
    path = Path(path)
    try:
        raw = path.read_bytes()                   # read once: the digest and the array are of the same bytes
        if path.suffix == ".npz":
            with np.load(io.BytesIO(raw), allow_pickle=False) as z:
                pred = z["pred"]
        else:
            pred = np.load(io.BytesIO(raw), allow_pickle=False)
    except FileNotFoundError:
        raise UserError(f"--predictions {path} does not exist") from None
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise UserError(f"--predictions {path} is not a .npy of shape (frames, queries), nor an .npz holding one "
                        f"as 'pred' ({exc})") from None
    if pred.shape != shape or pred.dtype.kind != "f":
        raise UserError(f"--predictions {path} holds {pred.shape} {pred.dtype}; the queries file asks {shape} "
                        "floats (frames, queries), in its order")
    if not np.isfinite(pred).all():
        raise UserError(f"--predictions {path}: {int((~np.isfinite(pred)).sum())} values are NaN or infinite")
    return pred.astype(np.float32), hashlib.sha256(raw).hexdigest()


def offline_block(name: str, inputs: list[str], predictions_sha256: str, queries_sha256: str) -> tuple[dict, dict]:
    """The ``method`` and ``offline`` blocks of an offline record: what the submitter says the
    method saw, and the files the figures come from."""
    method = {"name": name, "version": "offline", "params": {}, "track": "oracle" if "mesh" in inputs else "sensor",
              "inputs": sorted(inputs), "parameter_count": None, "device": "cpu", "training_data": None}
    return method, {"timed": False, "self_reported": True, "predictions_sha256": predictions_sha256,
                    "queries_sha256": queries_sha256}
