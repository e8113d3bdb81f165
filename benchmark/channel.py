"""The wire between the harness and a method's worker process: one message is a JSON header
and the raw bytes of its arrays, over a pipe.

Nothing is unpickled on either side: a header is JSON, an array is a dtype from
:data:`DTYPES`, a shape and its bytes, and the reader checks each against the bytes it got. The
harness reads with a deadline (:class:`ChannelTimeout`), so a method that hangs cannot hang it;
a worker that dies or writes garbage is a :class:`ChannelClosed`.

An :class:`~core.types.Observation` travels as its arrays (``keypoints``, ``surface_points``,
``keypoint_confidence``, ``mesh.vertices``, ``mesh.faces``, ``camera_poses``) and the camera
models in the header; the worker rebuilds it read-only (:func:`decode_observation`).
"""

from __future__ import annotations

import json
import os
import select
import struct
import time

import numpy as np

from core.types import Camera, CameraModel, Mesh, Observation, cameras_at, read_only

DTYPES = ("float32", "float64", "int32", "int64", "uint8", "bool")
MAX_HEADER_BYTES = 1 << 20
MAX_ARRAY_BYTES = 1 << 31
_LENGTH = struct.Struct("<Q")


class ChannelClosed(Exception):
    """The other end is gone or sent something that is not a message."""


class ChannelTimeout(Exception):
    """No message within the deadline."""


def _write_all(fd: int, data: bytes | memoryview, deadline: float | None) -> None:
    view = memoryview(data)
    while view:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([], [fd], [], left)[1]:
                raise ChannelTimeout("the other end stopped reading")
        try:
            view = view[os.write(fd, view[: 1 << 20]):]
        except BlockingIOError:
            continue
        except (BrokenPipeError, OSError) as exc:
            raise ChannelClosed(f"the pipe is closed ({exc})") from None


def _read_exact(fd: int, count: int, deadline: float | None) -> bytes:
    chunks, left = [], count
    while left:
        if deadline is not None:
            wait = deadline - time.monotonic()
            if wait <= 0 or not select.select([fd], [], [], wait)[0]:
                raise ChannelTimeout("no answer in time")
        try:
            chunk = os.read(fd, min(left, 1 << 20))
        except BlockingIOError:
            continue
        except OSError as exc:
            raise ChannelClosed(f"the pipe is closed ({exc})") from None
        if not chunk:
            raise ChannelClosed("the other end closed the pipe")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def send(fd: int, header: dict, arrays: dict[str, np.ndarray] | None = None, deadline: float | None = None) -> None:
    """Write one message: ``header`` (JSON-able) and ``arrays`` (C-contiguous copies of each)."""
    arrays = {k: np.ascontiguousarray(v) for k, v in (arrays or {}).items() if v is not None}
    for name, a in arrays.items():
        if a.dtype.name not in DTYPES:
            raise TypeError(f"array {name!r} has dtype {a.dtype}, which the channel does not carry ({', '.join(DTYPES)})")
    head = json.dumps({**header, "arrays": [[k, a.dtype.name, list(a.shape)] for k, a in arrays.items()]},
                      allow_nan=False).encode()
    _write_all(fd, _LENGTH.pack(len(head)) + head, deadline)
    for a in arrays.values():
        _write_all(fd, a.reshape(-1).view(np.uint8).data if a.size else b"", deadline)


def receive(fd: int, deadline: float | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """Read one message: its header and its arrays (each a fresh, writable array)."""
    (length,) = _LENGTH.unpack(_read_exact(fd, _LENGTH.size, deadline))
    if length > MAX_HEADER_BYTES:
        raise ChannelClosed(f"a header of {length} bytes (at most {MAX_HEADER_BYTES})")
    try:
        header = json.loads(_read_exact(fd, length, deadline))
        specs = header.pop("arrays")
        layout = [(str(name), np.dtype(dtype), tuple(int(n) for n in shape)) for name, dtype, shape in specs]
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise ChannelClosed(f"not a message ({exc})") from None
    arrays = {}
    for name, dtype, shape in layout:
        if dtype.name not in DTYPES or any(n < 0 for n in shape):
            raise ChannelClosed(f"array {name!r}: dtype {dtype} shape {shape} is not carried")
        size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if size > MAX_ARRAY_BYTES:
            raise ChannelClosed(f"array {name!r} of {size} bytes (at most {MAX_ARRAY_BYTES})")
        arrays[name] = np.frombuffer(bytearray(_read_exact(fd, size, deadline)), dtype=dtype).reshape(shape)
    return header, arrays


def encode_observation(obs: Observation) -> tuple[dict, dict[str, np.ndarray]]:
    """``(header, arrays)`` of ``obs``: only what it holds (the harness already left out what the
    method did not declare)."""
    arrays = {"keypoints": obs.keypoints, "surface_points": obs.surface_points,
              "keypoint_confidence": obs.keypoint_confidence}
    if obs.mesh is not None:
        arrays.update({"mesh.vertices": obs.mesh.vertices, "mesh.faces": obs.mesh.faces})
    header = {"cameras": None}
    if obs.cameras is not None:
        header["cameras"] = [c.model.to_dict() for c in obs.cameras]
        arrays["camera_poses"] = np.stack([c.pose for c in obs.cameras]) if obs.cameras else np.zeros((0, 4, 4))
    return header, {k: v for k, v in arrays.items() if v is not None}


def decode_observation(header: dict, arrays: dict[str, np.ndarray]) -> Observation:
    """The :class:`Observation` :func:`encode_observation` sent, its arrays read-only."""
    mesh = None
    if "mesh.vertices" in arrays:
        mesh = Mesh(read_only(arrays["mesh.vertices"]), read_only(arrays["mesh.faces"]))
    cameras: tuple[Camera, ...] | None = None
    if header.get("cameras") is not None:
        cameras = cameras_at(arrays["camera_poses"], [CameraModel.from_dict(m) for m in header["cameras"]])
    return Observation(keypoints=read_only(arrays.get("keypoints")), surface_points=read_only(arrays.get("surface_points")),
                       mesh=mesh, keypoint_confidence=read_only(arrays.get("keypoint_confidence")), cameras=cameras)
