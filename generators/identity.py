"""A dataset's identity: the one hash that records and checkpoints name it by."""

from __future__ import annotations

import hashlib

from core.files import json_bytes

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