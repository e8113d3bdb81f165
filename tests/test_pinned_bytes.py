"""The bytes of the protocol, pinned: the small shared dataset of ``conftest.SMALL`` hashes to
the values below, array by array. A faster engine, sampler or sensor model must leave every
stored array as it is; when a change is meant to alter them, it bumps the protocol version
(``generators.PROTOCOL_HISTORY``) and sets the new digests here, in the same commit.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

PROTOCOL_CONTENT_HASH = "9389c8c65b2318f184681f4dec5347a26f7df6e8f72be958228819f9c42d16b9"
# sha256 (first 16 hex digits) of each array over the shards in name order (name, dtype, shape, bytes).
ARRAY_DIGESTS = {
    "keypoints": "156265ccd5490d00",
    "query_points": "c824bed66f793e52",
    "query_stratum": "acfec3af99eadf11",
    "sdf": "6a4c1651bf72faac",
    "stereo-1/camera_poses": "655073b2fc0980c0",
    "stereo-1/keypoint_confidence": "fe32720682ca704d",
    "stereo-1/keypoints": "1ffd5251510c2fe5",
    "stereo-1/surface_points": "45c6ff75b65e4ece",
    "stereo-1/valid_pixels": "f4fb5bad8c90011f",
    "surface_normals": "d20f440edaee7aae",
    "surface_points": "c5951209df3f698e",
    "tof-1-mono/camera_poses": "655073b2fc0980c0",
    "tof-1-mono/keypoint_confidence": "c2d97099b1e506a2",
    "tof-1-mono/keypoints": "6c6f88cdfc46830f",
    "tof-1-mono/surface_points": "c5245fb92ef8e2f4",
    "tof-1-mono/valid_pixels": "06da0b270b44b5ce",
    "tof-1/camera_poses": "655073b2fc0980c0",
    "tof-1/keypoint_confidence": "dc598f0047d5cfb5",
    "tof-1/keypoints": "d0f48ebcb61d48f4",
    "tof-1/surface_points": "1b9f4c6f7de90548",
    "tof-1/valid_pixels": "06da0b270b44b5ce",
    "tof-2/camera_poses": "638a6faa44be1389",
    "tof-2/keypoint_confidence": "2197747931cc37de",
    "tof-2/keypoints": "acc4dbd124e6394f",
    "tof-2/surface_points": "2b3f1b49f1c091a4",
    "tof-2/valid_pixels": "fa47ae308e57f035",
    "vertices": "135ae4aa91142ab0",
}


def array_digests(dataset) -> dict[str, str]:
    card = json.loads((dataset / "dataset.json").read_text())
    digests: dict[str, hashlib._Hash] = {}
    for shard in sorted(card["shards"]):
        with np.load(dataset / shard) as z:
            for name in sorted(z.files):
                a = np.ascontiguousarray(z[name])
                h = digests.setdefault(name, hashlib.sha256())
                h.update(f"{shard} {a.dtype} {a.shape}".encode())
                h.update(a.tobytes())
    return {name: h.hexdigest()[:16] for name, h in digests.items()}


def test_every_stored_array_keeps_its_bytes(small_dataset):
    changed = {name: digest for name, digest in array_digests(small_dataset).items()
               if ARRAY_DIGESTS.get(name) != digest}
    assert not changed, f"stored arrays changed: {sorted(changed)} (bump the protocol if this is meant)"
    assert set(array_digests(small_dataset)) == set(ARRAY_DIGESTS)


def test_the_content_hash_is_pinned(small_dataset):
    card = json.loads((small_dataset / "dataset.json").read_text())
    assert card["content_hash"] == PROTOCOL_CONTENT_HASH


def test_the_identity_does_not_depend_on_the_parquet_writer(small_dataset, tmp_path):
    """The manifest rewritten by another writer setup (compression, a writer's own metadata, as a
    new pyarrow release writes its version) has other file bytes and the same identity."""
    import pyarrow.parquet as pq

    from generators.identity import content_hash, manifest_digest

    card = json.loads((small_dataset / "dataset.json").read_text())
    table = pq.read_table(small_dataset / "manifest.parquet")
    other = tmp_path / "manifest.parquet"
    pq.write_table(table.replace_schema_metadata({"writer": "another pyarrow"}), other, compression="zstd")
    assert other.read_bytes() != (small_dataset / "manifest.parquet").read_bytes()
    assert manifest_digest(pq.read_table(other)) == card["manifest_content_sha256"]
    assert content_hash({**card, "manifest_sha256": "0" * 64}) == card["content_hash"]
