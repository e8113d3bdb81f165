"""``validate``: every check a consumer relies on, collected as a list of problems (empty = valid)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from generators.leakage import LeakageReport, leakage_report
from generators.writer import content_hash, file_sha256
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
    faces = np.load(faces_path)

    hashes = {}
    for rel, expected in card["shards"].items():
        path = root / rel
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
    problems += _check_manifest(manifest, card)
    rows = manifest.to_pydict()
    per_shard: dict[str, int] = {}
    for shard in rows["shard"]:
        per_shard[shard] = per_shard.get(shard, 0) + 1
    sizes = {"Q": card["config"]["queries"], "S": card["config"]["surface_points"], "V": int(faces.max()) + 1}
    for rel in card["shards"]:
        if rel in hashes:
            name = Path(rel).stem
            problems += _check_shard(root / rel, name, per_shard.get(name, 0), sizes,
                                     name.split("-")[0] != "train" or card["config"]["train_vertices"])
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


def _check_shard(path: Path, name: str, rows: int, sizes: dict, needs_vertices: bool) -> list[str]:
    spec = load_schema("shard")["arrays"]
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        return [f"{name}: unreadable ({exc})"]
    problems = []
    sizes = {**sizes, "n": rows}
    for key, s in spec.items():
        if key not in arrays:
            if key != "vertices" or needs_vertices:
                problems.append(f"{name}: array {key!r} is missing")
            continue
        a = arrays[key]
        if str(a.dtype) != s["dtype"]:
            problems.append(f"{name}: {key} has dtype {a.dtype}, expected {s['dtype']}")
        if a.shape != _dims(s["shape"], sizes):
            problems.append(f"{name}: {key} has shape {a.shape}, expected {_dims(s['shape'], sizes)}")
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            problems.append(f"{name}: {key} holds {int((~np.isfinite(a)).sum())} NaN/inf values")
        if "values" in s and not np.isin(a, s["values"]).all():
            problems.append(f"{name}: {key} holds values outside {s['values']}")
    return problems
