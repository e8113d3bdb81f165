"""``generate``: plan -> shards (parallel, resumable) -> manifest -> dataset card.

Layout (docs/ARCHITECTURE.md, a dataset on disk): ``OUT/<dataset>/<protocol version>/`` holding ``generation.json``
(the config lock, written first), ``faces.npy``, ``shards/<split>-<NNNNN>.npz``,
``manifest.parquet`` and ``dataset.json`` (written last: its presence means complete).
A shard is the unit of work: finished shards are kept across interruptions and skipped
on rerun, if this config's runs wrote them (their receipts, name and sha256, are in
``progress.json``; any other shard file is built again); the result is byte-identical
whatever the worker count.
"""

from __future__ import annotations

import errno
import io
import json
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow.parquet as pq

from core.errors import UserError
from core.files import json_bytes, npy_bytes, npz_bytes, parquet_bytes
from core.shards import Shard
from generators import GENERATOR_VERSION, protocol_version
from generators.bodies import load_body_model
from generators.card import MOTION_LICENCES, QUERY_ARRAYS, query_counts, shard_statistics
from generators.executors import Executor, run_tasks
from generators.ground_truth import check_closed, check_outward
from generators.identity import content_hash, manifest_digest
from generators.plan import GenerateConfig, Plan, SampleSpec, empty_splits, make_plan
from generators.sensors.profiles import PROFILES
from generators.shard_builder import build_shard, worker_body
from generators.splits import SPLITS
from generators.storage import Storage


def dataset_storage(out: Path | str, config: GenerateConfig) -> Storage:
    """``out/<dataset>/<version>``, a folder or a URL."""
    return Storage(out).child(config.dataset).child(protocol_version(config.dataset))


def _lock(root: Storage, config: GenerateConfig) -> None:
    """Record the config, or refuse a directory that holds another one."""
    wanted = {"protocol_version": protocol_version(config.dataset), "config": config.to_dict()}
    if root.exists("generation.json"):
        held = json.loads(root.read_bytes("generation.json"))
        if held != wanted:
            raise UserError(f"{root} holds a dataset made with another config ({root}/generation.json); "
                            "use another --out, or delete that directory to start over")
        return
    if not root.is_empty():
        raise UserError(f"{root} is not empty and is not a dataset of this generator; use another --out")
    root.makedirs()
    root.write_bytes("generation.json", json_bytes(wanted))


def _build_and_write(config: GenerateConfig, name: str, specs: list[SampleSpec], root: Storage,
                     file: str) -> tuple[str, dict]:
    """Worker task: build one shard and write it atomically. Returns (shard name, stage seconds)."""
    arrays, timing = build_shard(worker_body(config.body, config.smplh_dir), config, specs)
    t = time.perf_counter()
    root.write_bytes(file, npz_bytes(arrays))
    return name, {"body": timing.body, "sampling": timing.sampling, "ground_truth": timing.ground_truth,
                  "sensors": timing.sensors, "writing": time.perf_counter() - t, "samples": len(specs)}


@dataclass
class GenerateReport:
    path: Path | str
    samples: int
    built_shards: int
    seconds: float
    stage_seconds: dict


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="shard", desc="generate", disable=not enabled, file=sys.stderr)


PROGRESS = "progress.json"


def _receipts(root: Storage, config: GenerateConfig) -> dict[str, str]:
    """The shards this config's earlier runs wrote into ``root`` (name -> sha256), from
    :data:`PROGRESS`; none if it is missing, unreadable or from another config."""
    try:
        held = json.loads(root.read_bytes(PROGRESS))
    except (OSError, ValueError):
        return {}
    return held.get("shards", {}) if held.get("config") == config.to_dict() else {}


def _trusted_shards(root: Storage, plan: Plan) -> set[str]:
    """The plan's shards already in ``root`` that this config's runs wrote (a receipt whose
    sha256 the file still has); any other shard file is removed, to be built again."""
    receipts, trusted = _receipts(root, plan.config), set()
    for file in root.names("shards"):
        name = file.removesuffix(".npz")
        if name in plan.shards and receipts.get(name) == root.sha256(f"shards/{file}"):
            trusted.add(name)
        else:
            root.remove(f"shards/{file}")      # left by another config or run, or altered: not this dataset's
    return trusted


def _run_shards(plan: Plan, todo: list[str], root: Storage, executor: Executor, progress: bool,
                receipts: dict[str, str]) -> dict:
    """Build the ``todo`` shards; each finished one gets its receipt in :data:`PROGRESS`."""
    stages = {"body": 0.0, "sampling": 0.0, "ground_truth": 0.0, "sensors": 0.0, "writing": 0.0, "samples": 0}
    tasks = {n: (plan.config, n, plan.shards[n], root, f"shards/{n}.npz") for n in todo}
    with _progress(len(todo), progress) as bar:
        for name, (_, times) in run_tasks(executor, _build_and_write, tasks):
            receipts[name] = root.sha256(f"shards/{name}.npz")
            root.write_bytes(PROGRESS, json_bytes({"config": plan.config.to_dict(), "shards": receipts}))
            for k in stages:
                stages[k] += times[k]
            bar.update()
    return stages


def _manifest(plan: Plan, body_params: dict[str, np.ndarray]):
    import pyarrow as pa

    s = plan.samples
    cols = {
        "sample_id": pa.array([x.sample_id for x in s], pa.string()),
        "split": pa.array([x.split for x in s], pa.string()),
        "sequence_id": pa.array([x.sequence_id for x in s], pa.string()),
        "subject": pa.array([x.subject for x in s], pa.string()),
        "motion": pa.array([x.motion for x in s], pa.string()),
        "frame_index": pa.array([x.frame_index for x in s], pa.int32()),
        "time_s": pa.array([x.time_s for x in s], pa.float64()),
        "shape_variant": pa.array([x.shape_variant for x in s], pa.int8()),
        "shard": pa.array([x.shard for x in s], pa.string()),
        "row": pa.array([x.row for x in s], pa.int32()),
        "shape": pa.array([list(x.shape) for x in s], pa.list_(pa.float64())),
        "pose": pa.array(body_params["poses"].reshape(len(s), -1).tolist(), pa.list_(pa.float64())),
        "trans": pa.array(body_params["trans"].tolist(), pa.list_(pa.float64())),
    }
    return pa.table(cols)


def generate(config: GenerateConfig, out: Path | str, workers: int = 1, progress: bool = True,
             executor: Executor | None = None, warn: Callable[[str], None] = lambda _: None) -> GenerateReport:
    """Generate (or finish) the dataset of ``config`` under ``out`` (a folder or an fsspec URL);
    returns where it is. Shards are built by ``executor`` (default: ``workers`` local
    processes), which must reach ``out`` by the same name; the manifest and the card are
    written here. ``warn`` gets a line, before any shard is built, when a split with a share
    will be empty (:func:`generators.plan.empty_splits`)."""
    executor = executor or Executor("local", workers)
    start = time.perf_counter()
    root = dataset_storage(out, config)
    try:
        _lock(root, config)
        if root.exists("dataset.json"):  # finished earlier with this config: leave it as it is, if it is whole
            card = json.loads(root.read_bytes("dataset.json"))
            damaged = _damaged_shards(root, card)
            if not damaged:
                samples = sum(c["samples"] for c in card["counts"].values())
                return GenerateReport(root.path(), samples, 0, time.perf_counter() - start, {})
            root.remove("dataset.json")                  # unfinished again until the damaged shards are rebuilt
            for file in damaged:
                root.remove(file)
            whole = {f.removeprefix("shards/").removesuffix(".npz"): d for f, d in card["shards"].items() if f not in damaged}
            root.write_bytes(PROGRESS, json_bytes({"config": config.to_dict(), "shards": whole}))
        root.makedirs("shards")
        root.remove_temporaries()
        root.remove_temporaries("shards")
        body = load_body_model(config.body, config.smplh_dir)
        check_closed(body.faces)
        plan = make_plan(config, body)
        _check_first_mesh(plan, body)             # a broken body model is an error, before any warning
        if (line := empty_splits(plan)) is not None:
            warn(line)
        root.write_bytes("faces.npy", npy_bytes(body.faces.astype(np.int32)))
        done = _trusted_shards(root, plan)
        todo = [n for n in plan.shards if n not in done]
        receipts = {n: d for n, d in _receipts(root, config).items() if n in done}
        stages = _run_shards(plan, todo, root, executor, progress, receipts)
        root.remove_temporaries("shards")             # left by a task whose worker died mid-write
        shard_hashes = {f"shards/{n}.npz": root.sha256(f"shards/{n}.npz") for n in plan.shards}
        params = _pose_parameters(plan)
        manifest = parquet_bytes(_manifest(plan, params))
        root.write_bytes("manifest.parquet", manifest)
        stats = shard_statistics(query_counts(*Shard(root.read_bytes(f"shards/{n}.npz"), n).arrays(QUERY_ARRAYS).values())
                                 for n in plan.shards)
        card = _card(config, body, plan, shard_hashes, stats, root, manifest_digest(pq.read_table(io.BytesIO(manifest))))
        root.write_bytes("dataset.json", json_bytes(card))
    except OSError as exc:
        if exc.errno == errno.ENOSPC:
            raise UserError(f"disk full while writing {root}; free some space and rerun the same command "
                            "(finished shards are kept)") from None
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOTDIR, errno.EEXIST):
            raise UserError(f"cannot write the dataset under {root}: {exc.strerror} ({exc.filename}); "
                            "give --out a folder you can write to") from None
        raise
    return GenerateReport(root.path(), len(plan.samples), len(todo), time.perf_counter() - start, stages)


def _damaged_shards(root: Storage, card: dict) -> list[str]:
    """The shard files of a finished dataset's card that are missing or whose sha256 differs."""
    return [file for file, digest in card["shards"].items() if not root.exists(file) or root.sha256(file) != digest]


def _check_first_mesh(plan: Plan, body) -> None:
    """Pose the first sample before any shard is built: an inside-out body model (its SDF would
    be positive everywhere) is refused with one line, not after a worker's first shard."""
    spec = plan.samples[0]
    motion = plan.motions[spec.sequence_index]
    height = np.array([np.nan if motion.pelvis_height is None else motion.pelvis_height])
    posed = body.pose(motion.poses[[spec.frame_index]], motion.trans[[spec.frame_index]], np.array([spec.shape]), height)
    check_outward(posed.vertices[0], body.faces)


def _pose_parameters(plan: Plan) -> dict[str, np.ndarray]:
    """The pose parameters of every sample, straight from the plan's motions (no posing)."""
    poses = np.stack([plan.motions[s.sequence_index].poses[s.frame_index] for s in plan.samples])
    trans = np.stack([plan.motions[s.sequence_index].trans[s.frame_index] for s in plan.samples])
    return {"poses": poses, "trans": trans}


def _card(config, body, plan: Plan, shard_hashes: dict, stats: dict, root: Storage, manifest_digest_value: str) -> dict:
    counts = {}
    for split in SPLITS:
        specs = [s for s in plan.samples if s.split == split]
        counts[split] = {"sequences": len({s.sequence_id for s in specs}), "samples": len(specs),
                         "shards": sum(1 for n in plan.shards if n.startswith(split + "-"))}
    card = {
        "name": config.dataset,
        "version": protocol_version(config.dataset),
        "generator_version": GENERATOR_VERSION,
        "body_model": {"name": body.name, "version": body.version, "licence": body.licence,
                       "shape_labels": list(body.shape_labels), "vertices": int(body.faces.max()) + 1,
                       "faces": int(len(body.faces))},
        "motion_source": {"name": "procedural" if config.dataset == "synthetic" else config.dataset,
                          "licence": MOTION_LICENCES[config.dataset],
                          "sequences": sum(m is not None for m in plan.motions), "skipped": plan.skipped},
        "config": config.to_dict(),
        "seed": config.seed,
        "counts": counts,
        "shards": shard_hashes,
        "faces_sha256": root.sha256("faces.npy"),
        "manifest_sha256": root.sha256("manifest.parquet"),
        "manifest_content_sha256": manifest_digest_value,
        "observations": {name: PROFILES[name].to_dict() for name in config.observations},
        "statistics": stats,
        "conventions": {"units": "metres", "frame": "world, z up, floor at z = 0",
                        "sdf_sign": "positive outside", "query_stratum": {"0": "near", "1": "mid", "2": "uniform"}},
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    card["content_hash"] = content_hash(card)
    return card
