"""The wire between the harness and a method's worker process: one message is a JSON header
and the raw bytes of its arrays, over a pipe, written with one ``writev`` and read through a
buffer (:class:`Reader`), so that a small message costs one system call each way.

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


class ReplyTooLarge(Exception):
    """A message holds more arrays or more bytes than the call's answer may (the reader stops before reading them)."""


IOV_MAX = 1024                   # buffers one writev takes at most (Linux)
READ_BYTES = 1 << 20             # the most one read asks for


def _wait(fd: int, for_write: bool, deadline: float | None) -> None:
    """Block until ``fd`` is ready (a non-blocking end), at most until ``deadline`` (``None``: for as long as it takes)."""
    wait = None if deadline is None else max(deadline - time.monotonic(), 0.0)
    ready = select.select([], [fd], [], wait)[1] if for_write else select.select([fd], [], [], wait)[0]
    if not ready:
        raise ChannelTimeout("the other end stopped reading" if for_write else "no answer in time")


def _write_all(fd: int, pieces: list, deadline: float | None) -> None:
    """Write ``pieces`` (bytes-like) in order, as few system calls as the pipe takes: one
    ``writev`` for a message that fits in the pipe's buffer."""
    views = [memoryview(p).cast("B") for p in pieces]
    views = [v for v in views if len(v)]
    while views:
        try:
            written = os.writev(fd, views[:IOV_MAX])
        except BlockingIOError:
            _wait(fd, True, deadline)
            continue
        except OSError as exc:
            raise ChannelClosed(f"the pipe is closed ({exc})") from None
        while written:
            if written >= len(views[0]):
                written -= len(views.pop(0))
            else:
                views[0], written = views[0][written:], 0


class Reader:
    """The reading end of a pipe (non-blocking), buffered: a message that arrived whole is taken
    in one read. ``take`` waits until ``deadline`` (``None``: for as long as it takes); with
    ``awake_s`` it first polls the pipe for that many seconds before it sleeps in ``select``, so
    that a message that comes soon finds the process on a warm core, not asleep. ``polls`` and
    ``sleeps`` count the reads that found nothing while awake and the waits in ``select``."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._buffer = bytearray()
        self.polls = self.sleeps = 0

    def _read(self, count: int) -> bytes | None:
        """One read of up to what is missing (``None``: nothing there yet)."""
        try:
            chunk = os.read(self.fd, min(READ_BYTES, max(count - len(self._buffer), 1 << 16)))
        except BlockingIOError:
            return None
        except OSError as exc:
            raise ChannelClosed(f"the pipe is closed ({exc})") from None
        if not chunk:
            raise ChannelClosed("the other end closed the pipe")
        return chunk

    def take(self, count: int, deadline: float | None, awake_s: float = 0.0) -> bytearray:
        """The next ``count`` bytes (a fresh, writable buffer)."""
        poll_until = time.monotonic() + awake_s
        while len(self._buffer) < count:
            chunk = self._read(count)
            if chunk is None:
                if time.monotonic() >= poll_until:
                    self.sleeps += 1
                    _wait(self.fd, False, deadline)
                else:
                    self.polls += 1
                continue
            self._buffer += chunk
        out = self._buffer[:count]
        del self._buffer[:count]
        return out


def send(fd: int, header: dict, arrays: dict[str, np.ndarray] | None = None, deadline: float | None = None) -> None:
    """Write one message: ``header`` (JSON-able) and ``arrays`` (C-contiguous copies of each)."""
    arrays = {k: np.ascontiguousarray(v) for k, v in (arrays or {}).items() if v is not None}
    for name, a in arrays.items():
        if a.dtype.name not in DTYPES:
            raise TypeError(f"array {name!r} has dtype {a.dtype}, which the channel does not carry ({', '.join(DTYPES)})")
    head = json.dumps({**header, "arrays": [[k, a.dtype.name, list(a.shape)] for k, a in arrays.items()]},
                      allow_nan=False).encode()
    _write_all(fd, [_LENGTH.pack(len(head)) + head, *(a.reshape(-1).view(np.uint8) for a in arrays.values())], deadline)


def receive(reader: Reader, deadline: float | None = None, awake_s: float = 0.0, max_arrays: int | None = None,
            max_bytes: int | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """Read one message: its header and its arrays (each a fresh, writable array); ``awake_s``:
    seconds to poll for its start before sleeping (:meth:`Reader.take`). With ``max_arrays`` /
    ``max_bytes`` (the harness reading a reply) a message announcing more arrays, or more bytes
    of header and arrays together, is a :class:`ReplyTooLarge` before any of its arrays is read."""
    (length,) = _LENGTH.unpack(reader.take(_LENGTH.size, deadline, awake_s))
    if length > MAX_HEADER_BYTES:
        raise ChannelClosed(f"a header of {length} bytes (at most {MAX_HEADER_BYTES})")
    try:
        header = json.loads(reader.take(length, deadline))
        specs = header.pop("arrays")
        layout = [(str(name), np.dtype(dtype), tuple(int(n) for n in shape)) for name, dtype, shape in specs]
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise ChannelClosed(f"not a message ({exc})") from None
    sizes = []
    for name, dtype, shape in layout:
        if dtype.name not in DTYPES or any(n < 0 for n in shape):
            raise ChannelClosed(f"array {name!r}: dtype {dtype} shape {shape} is not carried")
        sizes.append(int(np.prod(shape, dtype=np.int64)) * dtype.itemsize)
        if sizes[-1] > MAX_ARRAY_BYTES:
            raise ChannelClosed(f"array {name!r} of {sizes[-1]} bytes (at most {MAX_ARRAY_BYTES})")
    if max_arrays is not None and len(layout) > max_arrays:
        raise ReplyTooLarge(f"{len(layout)} arrays where the answer has at most {max_arrays}")
    if max_bytes is not None and length + sum(sizes) > max_bytes:
        raise ReplyTooLarge(f"{length + sum(sizes)} bytes where the answer needs at most {max_bytes}")
    arrays = {}
    for (name, dtype, shape), size in zip(layout, sizes):
        arrays[name] = np.frombuffer(reader.take(size, deadline), dtype=dtype).reshape(shape)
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
