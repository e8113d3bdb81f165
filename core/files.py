"""Atomic, byte-deterministic files: shards, the manifest, the dataset card, records, checkpoints.

Every file is written to ``<name>.tmp-<pid>`` in its final directory and renamed into place,
so no partial file is ever visible under its final name. NPZ archives carry a fixed zip
timestamp, so the same arrays always give the same bytes.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temp file in the same directory (fsync, rename)."""
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An uncompressed ``.npz`` (readable by ``np.load``) whose bytes depend only on the arrays."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue())
    return buffer.getvalue()


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Write ``arrays`` atomically to ``path``; returns the file's sha256."""
    data = npz_bytes(arrays)
    atomic_write(path, data)
    return hashlib.sha256(data).hexdigest()


def npy_bytes(array: np.ndarray) -> bytes:
    """One array as the bytes of a ``.npy`` file."""
    member = io.BytesIO()
    np.lib.format.write_array(member, np.ascontiguousarray(array), allow_pickle=False)
    return member.getvalue()


def file_name(name: str, suffix: str = ".json") -> str:
    """The file a method's record (or log) of ``name`` goes to: ``module:Class`` and paths made one
    safe name (``:`` and ``/`` become ``_``)."""
    return name.replace(":", "_").replace("/", "_") + suffix


def json_bytes(obj: dict) -> bytes:
    """Pretty JSON, keys sorted."""
    return (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode()


def write_json(path: Path, obj: dict) -> None:
    """Pretty JSON, keys sorted, written atomically."""
    atomic_write(path, json_bytes(obj))


def parquet_bytes(table) -> bytes:
    """A pyarrow Table as the bytes of a Parquet file."""
    import pyarrow.parquet as pq

    sink = io.BytesIO()
    pq.write_table(table, sink)
    return sink.getvalue()


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
