"""``validate``: every check a consumer relies on, collected as a list of problems (empty = valid)."""

from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from core.errors import UserError
from core.files import file_sha256
from core.shards import SHARD_NAME, Shard
from core.types import IDEAL
from dataset.leakage import LeakageReport, leakage_report
from generators.bodies import BODY_LICENCES
from generators.card import MOTION_LICENCES, QUERY_ARRAYS, query_counts, shard_statistics
from generators.identity import content_hash, manifest_digest
from generators.sensors.profiles import PROFILES
from schemas import load_schema


def _dims(shape: list, sizes: dict) -> tuple:
    return tuple(sizes[d] if isinstance(d, str) else d for d in shape)


def validate_dataset(root: Path) -> list[str]:
    """Problems found in the dataset at ``root`` (a ``<dataset>/<version>`` directory)."""
    import jsonschema
    import pyarrow.parquet as pq

    root = Path(root)
    card_path = root / "dataset.json"
    if not card_path.exists():
        return [f"{card_path} is missing: not a finished dataset (rerun generate to finish it)"]
    try:
        card = json.loads(card_path.read_text())
    except json.JSONDecodeError as exc:
        return [f"dataset.json is not valid JSON: {exc}"]
    problems = [f"dataset.json: {e.message} (at /{'/'.join(map(str, e.path))})"
                for e in jsonschema.Draft202012Validator(load_schema("dataset_card")).iter_errors(card)]
    if problems:
        return problems

    faces_path = root / "faces.npy"
    if not faces_path.exists():
        return problems + ["faces.npy is missing"]
    if file_sha256(faces_path) != card["faces_sha256"]:
        problems.append("faces.npy: sha256 differs from the card")
    try:
        faces = np.load(faces_path)
    except (ValueError, OSError, EOFError) as exc:
        return problems + [f"faces.npy: unreadable ({exc})"]

    hashes = {}
    for rel, expected in card["shards"].items():
        path = root / rel
        if rel != f"shards/{path.stem}.npz" or not SHARD_NAME.fullmatch(path.stem):
            problems.append(f"{rel}: not a shard of this dataset (shards/<split>-<NNNNN>.npz)")
            continue
        if not path.exists():
            problems.append(f"{rel}: missing")
            continue
        hashes[rel] = file_sha256(path)
        if hashes[rel] != expected:
            problems.append(f"{rel}: sha256 {hashes[rel][:12]}... differs from the card's {expected[:12]}... (corrupted or edited)")
    manifest_path = root / "manifest.parquet"
    if not manifest_path.exists():
        return problems + ["manifest.parquet is missing"]
    if file_sha256(manifest_path) != card["manifest_sha256"]:
        problems.append("manifest.parquet: sha256 differs from the card (the splits or the sample list were edited)")
    if content_hash(card) != card["content_hash"]:
        problems.append("content_hash does not match the card's files and config (the card was edited)")

    try:
        manifest = pq.read_table(manifest_path)
    except Exception as exc:  # pyarrow raises several types for unreadable files
        return problems + [f"manifest.parquet: unreadable ({exc})"]
    if "manifest_content_sha256" in card and manifest_digest(manifest) != card["manifest_content_sha256"]:
        problems.append("manifest.parquet: its content differs from the card's manifest_content_sha256 (edited)")
    problems += _check_manifest(manifest, card)
    rows = manifest.to_pydict()
    per_shard: dict[str, int] = {}
    for shard in rows["shard"]:
        per_shard[shard] = per_shard.get(shard, 0) + 1
    sizes = {"Q": card["config"]["queries"], "S": card["config"]["surface_points"], "V": int(faces.max()) + 1}
    problems += _check_profiles(card) + _check_card_statements(card)
    cameras = {p: len(card["observations"].get(p, {}).get("cameras", [])) for p in card["config"]["observations"]
               if p != IDEAL}
    counts = []                               # each sound shard's query counts, read in the same pass
    for rel in hashes:
        name = Path(rel).stem
        try:
            arrays = Shard(root / rel, name).arrays()
        except UserError as exc:
            problems.append(str(exc))
            continue
        found = _check_shard(arrays, name, per_shard.get(name, 0), sizes,
                             name.split("-")[0] != "train" or card["config"]["train_vertices"], cameras)
        problems += found
        if not found:
            counts.append(query_counts(*(arrays[k] for k in QUERY_ARRAYS)))
    if len(counts) == len(card["shards"]) and \
            json.loads(json.dumps(shard_statistics(counts))) != card["statistics"]:
        problems.append("dataset.json: statistics differ from the shards' queries (the card was edited)")
    return problems


def _check_card_statements(card: dict) -> list[str]:
    """What the card states beside its files: its licences are those this generator writes for
    its body model and motion source, and it was created at a real time, not in the future."""
    problems = []
    body, source = card["body_model"], card["motion_source"]
    if BODY_LICENCES.get(body["name"]) != body["licence"]:
        problems.append(f"dataset.json: body_model.licence is not {body['name']}'s licence (the card was edited)")
    if MOTION_LICENCES.get(card["name"]) != source["licence"]:
        problems.append(f"dataset.json: motion_source.licence is not the licence of {card['name']} (the card was edited)")
    try:
        created = datetime.fromisoformat(card["created"])
        if created.tzinfo is None or created > datetime.now(timezone.utc) + timedelta(minutes=5):
            problems.append(f"dataset.json: created {card['created']!r} is not a past UTC time (the card was edited)")
    except (TypeError, ValueError):
        problems.append(f"dataset.json: created {card['created']!r} is not an ISO 8601 time (the card was edited)")
    return problems


def _check_profiles(card: dict) -> list[str]:
    """The card's observation profiles are those of its config, defined as this release defines them."""
    problems = []
    for name in card["config"]["observations"]:
        if name not in card["observations"]:
            problems.append(f"dataset.json: observation profile {name!r} of the config is not described")
        elif name in PROFILES and card["observations"][name] != json.loads(json.dumps(PROFILES[name].to_dict())):
            problems.append(f"dataset.json: observation profile {name!r} differs from this release's definition "
                            "(generated by another version)")
    return problems


def manifest_leakage(rows: dict, card: dict) -> LeakageReport:
    """The leakage report of a manifest's columns (``rows``, as ``to_pydict`` gives them)."""
    return leakage_report(rows["split"], rows["sequence_id"], rows["subject"], rows["motion"],
                          card["config"].get("split_by", "sequence"))


def dataset_leakage(root: Path) -> LeakageReport:
    """The leakage report of the dataset at ``root``."""
    import pyarrow.parquet as pq

    card = json.loads((Path(root) / "dataset.json").read_text())
    rows = pq.read_table(Path(root) / "manifest.parquet", columns=["split", "sequence_id", "subject", "motion"]).to_pydict()
    return manifest_leakage(rows, card)


def _check_manifest(manifest, card: dict) -> list[str]:
    problems = []
    schema = load_schema("manifest")
    types = {f.name: str(f.type) for f in manifest.schema}
    for name, wanted in schema["columns"].items():
        if name not in types:
            problems.append(f"manifest.parquet: column {name!r} is missing")
        elif types[name] != wanted:
            problems.append(f"manifest.parquet: column {name!r} is {types[name]}, expected {wanted}")
    for name, wanted in schema["optional_columns"].items():
        if name in types and types[name] != wanted:
            problems.append(f"manifest.parquet: column {name!r} is {types[name]}, expected {wanted}")
    if problems:
        return problems
    rows = manifest.to_pydict()
    problems += manifest_leakage(rows, card).problems()
    bad = set(rows["split"]) - set(schema["constraints"]["split"])
    if bad:
        problems.append(f"manifest.parquet: unknown split names {sorted(bad)}")
    if len(set(rows["sample_id"])) != len(rows["sample_id"]):
        problems.append("manifest.parquet: duplicate sample ids")
    for split, count in card["counts"].items():
        if rows["split"].count(split) != count["samples"]:
            problems.append(f"manifest.parquet: {rows['split'].count(split)} {split} rows, the card says {count['samples']}")
    known = {Path(rel).stem for rel in card["shards"]}
    missing = set(rows["shard"]) - known
    if missing:
        problems.append(f"manifest.parquet: rows point to shards the card does not list: {sorted(missing)[:5]}")
    return problems


def _check_shard(arrays: dict[str, np.ndarray], name: str, rows: int, sizes: dict, needs_vertices: bool,
                 cameras: dict[str, int]) -> list[str]:
    """Problems of one shard's ``arrays``: every array of the schema (and of each camera
    profile, with ``cameras[profile]`` cameras) present with its dtype, shape and values."""
    schema = load_schema("shard")
    problems = []
    sizes = {**sizes, "n": rows}
    wanted = dict(schema["arrays"])
    for profile, count in cameras.items():
        wanted.update({f"{profile}/{k}": {**s, "shape": [count if d == "C" else d for d in s["shape"]]}
                       for k, s in schema["observation_arrays"].items()})
    for key, s in wanted.items():
        if key not in arrays:
            if key != "vertices" or needs_vertices:
                problems.append(f"{name}: array {key!r} is missing")
            continue
        a = arrays[key]
        if str(a.dtype) != s["dtype"]:
            problems.append(f"{name}: {key} has dtype {a.dtype}, expected {s['dtype']}")
        if a.shape != _dims(s["shape"], sizes):
            problems.append(f"{name}: {key} has shape {a.shape}, expected {_dims(s['shape'], sizes)}")
            continue
        finite = np.isfinite(a) if a.dtype.kind == "f" else np.ones(a.shape, bool)
        if "nan_where" in s:           # a missing joint is NaN exactly where its confidence is 0
            confidence = arrays.get(key.replace("keypoints", "keypoint_confidence"))
            if confidence is not None and confidence.shape == a.shape[:-1]:
                missing = confidence == 0
                if not np.array_equal(~finite.all(axis=-1), missing) or np.isinf(a).any():
                    problems.append(f"{name}: {key} is NaN other than where its confidence is 0")
                finite = np.ones(a.shape, bool)
        if not finite.all():
            problems.append(f"{name}: {key} holds {int((~finite).sum())} NaN/inf values")
        if "values" in s and not np.isin(a, np.asarray(s["values"], a.dtype)).all():
            problems.append(f"{name}: {key} holds values outside {s['values']}")
    return problems
