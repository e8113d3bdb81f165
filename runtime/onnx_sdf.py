"""Run an SDF exported by ``python cli.py export --format onnx`` with numpy and ONNX Runtime only.

Copy this file next to the ``.onnx`` file on the robot; it imports nothing else of the suite::

    from onnx_sdf import ExportedSDF, camera_arrays
    sdf = ExportedSDF("skelshell-tof1.onnx")
    poses, intrinsics = camera_arrays(cameras)       # or build the two arrays yourself
    d = sdf(queries, keypoints=keypoints, surface=surface, confidence=confidence,
            camera_poses=poses, camera_intrinsics=intrinsics)      # (N,) metres, negative inside

Inputs (float32, metres, world frame): ``queries (N, 3)``; ``keypoints (32, 3)``, NaN where the
estimator gave none (the graph fills them); ``surface (S, 3)`` the observed surface points;
``confidence (32,)`` (default: 1 each); ``camera_poses (C, 4, 4)`` world from camera, OpenCV axes
(x right, y down, z along the optical axis); ``camera_intrinsics (C, 8)`` fx, fy, cx, cy (pixels),
z_min, z_max (metres), width, height (pixels). A graph takes the inputs it declares (PoseFiLM:
keypoints, surface, queries; SkelShell: all of them; none of the cameras under ``ideal``: C = 0).
Queries go through the graph in blocks of ``block``: the exhaustive nearest-point search costs
``block x S`` per block.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

INTRINSICS = ("fx", "fy", "cx", "cy", "z_min", "z_max", "width", "height")


def camera_arrays(cameras) -> tuple[np.ndarray, np.ndarray]:
    """``(C, 4, 4)`` poses and ``(C, 8)`` intrinsics (:data:`INTRINSICS`) of ``cameras``: objects
    with a ``pose`` (4, 4) world-from-camera and a ``model`` holding the intrinsics as attributes
    (as the suite's ``core.types.Camera``); ``()`` or ``None`` for none."""
    cameras = tuple(cameras or ())
    poses = np.array([c.pose for c in cameras], np.float32).reshape(-1, 4, 4)
    intrinsics = np.array([[float(getattr(c.model, k)) for k in INTRINSICS] for c in cameras], np.float32)
    return poses, intrinsics.reshape(-1, len(INTRINSICS))


def _array(name: str, value, shape: tuple) -> np.ndarray:
    """``value`` as a C-contiguous float32 array of ``shape`` (-1: any length), or a ValueError
    that names the input and the shape it needs."""
    a = np.ascontiguousarray(value, np.float32)
    if a.ndim != len(shape) or any(s != -1 and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return a


class ExportedSDF:
    """An exported SDF graph: ``sdf(queries, **observation) -> (N,)`` float32 metres.

    Args:
        path: the ``.onnx`` file.
        block: queries per run of the graph.
        threads: ONNX Runtime's intra-op threads (0: its default).
    """

    def __init__(self, path: str | Path, block: int = 1024, threads: int = 0) -> None:
        import onnxruntime  # here: camera_arrays serves without it

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.inputs = tuple(i.name for i in self.session.get_inputs())
        self.block = block

    def __call__(self, queries, keypoints, surface, confidence=None, camera_poses=None,
                 camera_intrinsics=None) -> np.ndarray:
        frame = {"keypoints": _array("keypoints", keypoints, (32, 3)), "surface": _array("surface", surface, (-1, 3)),
                 "confidence": _array("confidence", np.ones(32) if confidence is None else confidence, (32,)),
                 "camera_poses": _array("camera_poses", np.zeros((0, 4, 4)) if camera_poses is None else camera_poses,
                                        (-1, 4, 4)),
                 "camera_intrinsics": _array("camera_intrinsics", np.zeros((0, 8)) if camera_intrinsics is None
                                             else camera_intrinsics, (-1, 8))}
        if len(frame["camera_poses"]) != len(frame["camera_intrinsics"]):
            raise ValueError(f"{len(frame['camera_poses'])} camera poses but {len(frame['camera_intrinsics'])} "
                             "rows of intrinsics")
        feeds = {name: frame[name] for name in self.inputs if name != "queries"}
        q = _array("queries", queries, (-1, 3))
        parts = [self.session.run(None, {**feeds, "queries": q[b:b + self.block]})[0]
                 for b in range(0, len(q), self.block)]
        return np.concatenate(parts) if parts else np.zeros(0, np.float32)
