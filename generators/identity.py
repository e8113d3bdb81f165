"""A dataset's identity: the one hash that records and checkpoints name it by."""

from __future__ import annotations

import hashlib

from core.files import json_bytes

LOCAL_CONFIG_KEYS = ("mocap_dir", "amass_dir", "smplh_dir")   # where the user's files lie: not what the data is


def manifest_digest(table) -> str:
    """sha256 of a manifest's content: each column (sorted by name) as its name, its Arrow type
    and its values in row order as JSON. Unlike the Parquet file's bytes it does not depend on
    the writer (pyarrow writes its own version into every file), so a dependency release cannot
    move a dataset's identity."""
    h = hashlib.sha256()
    for name in sorted(table.column_names):
        column = table.column(name)
        h.update(json_bytes({"name": name, "type": str(column.type), "values": column.to_pylist()}))
    return h.hexdigest()


def content_hash(card: dict) -> str:
    """The dataset's identity: sha256 over the hash of every file that defines its data (each
    shard, ``faces.npy``, the manifest's content (the splits, :func:`manifest_digest`), one line
    each, sorted) and of the config that made it (without the local folders it read from).
    Editing any of them, or the card's config, changes it; ``validate`` recomputes it. A card
    written before ``manifest_content_sha256`` existed (generator < 0.9.0) names its manifest by
    the file's bytes, and is read so."""
    config = {k: v for k, v in card["config"].items() if k not in LOCAL_CONFIG_KEYS}
    lines = [f"{name} {digest}" for name, digest in card["shards"].items()]
    manifest = (f"manifest {card['manifest_content_sha256']}" if "manifest_content_sha256" in card
                else f"manifest.parquet {card['manifest_sha256']}")
    lines += [f"faces.npy {card['faces_sha256']}", manifest, f"config {hashlib.sha256(json_bytes(config)).hexdigest()}"]
    return hashlib.sha256("\n".join(sorted(lines)).encode()).hexdigest()