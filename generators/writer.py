"""Atomic, byte-deterministic writers for shards, the manifest and the dataset card.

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


LOCAL_CONFIG_KEYS = ("mocap_dir", "amass_dir", "smplh_dir")   # where the user's files lie: not what the data is


def content_hash(card: dict) -> str:
    """The dataset's identity: sha256 over the hash of every file that defines its data (each
    shard, ``faces.npy``, ``manifest.parquet`` (the splits), one line each, sorted) and of the
    config that made it (without the local folders it read from). Editing any of them, or the
    card's config, changes it; ``validate`` recomputes it."""
    config = {k: v for k, v in card["config"].items() if k not in LOCAL_CONFIG_KEYS}
    lines = [f"{name} {digest}" for name, digest in card["shards"].items()]
    lines += [f"faces.npy {card['faces_sha256']}", f"manifest.parquet {card['manifest_sha256']}",
              f"config {hashlib.sha256(json_bytes(config)).hexdigest()}"]
    return hashlib.sha256("\n".join(sorted(lines)).encode()).hexdigest()