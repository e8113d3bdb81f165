"""Scale-out: generation on a Dask cluster gives the bytes of a local run, survives a worker
killed mid-task; DDP training with two processes."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest

from dataset.validate import validate_dataset
from generators import protocol_version
from generators.executors import Executor
from generators.pipeline import generate
from generators.plan import GenerateConfig

distributed = pytest.importorskip("distributed", reason="scale-out needs the dist extra (pip install '.[dist]')")

CONFIG = GenerateConfig(sequences=4, frames_per_sequence=2, queries=300, shard_size=10)   # 40 samples, 4 shards


def _hash(root) -> str:
    return json.loads((root / "dataset.json").read_text())["content_hash"]


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    return generate(CONFIG, tmp_path_factory.mktemp("local"), workers=1, progress=False).path


@pytest.mark.slow
def test_a_local_dask_cluster_writes_the_bytes_of_one_process(local_run, tmp_path):
    root = generate(CONFIG, f"file://{tmp_path}", progress=False, executor=Executor("dask", workers=2)).path
    assert validate_dataset(root) == []
    assert _hash(root) == _hash(local_run)
    for shard in (local_run / "shards").iterdir():
        assert (root / "shards" / shard.name).read_bytes() == shard.read_bytes()


@pytest.mark.slow
def test_generation_writes_to_an_fsspec_url_whole_files_only(local_run, tmp_path):
    """An fsspec URL (the in-memory file system: an object store's semantics) gets the bytes a
    local folder gets; a rerun resumes, and a temporary left by an interrupted writer goes."""
    import fsspec

    fs, url = fsspec.filesystem("memory"), f"memory://{tmp_path.name}/data"
    report = generate(CONFIG, url, progress=False)
    assert report.path == f"{url}/synthetic/{protocol_version('synthetic')}" and report.built_shards == len(list((local_run / "shards").iterdir()))
    remote = f"/{tmp_path.name}/data/synthetic/{protocol_version('synthetic')}"
    for shard in (local_run / "shards").iterdir():
        assert fs.cat_file(f"{remote}/shards/{shard.name}") == shard.read_bytes()
    assert json.loads(fs.cat_file(f"{remote}/dataset.json"))["content_hash"] == _hash(local_run)
    fs.rm(f"{remote}/dataset.json")
    fs.rm(f"{remote}/shards/{shard.name}")
    fs.pipe_file(f"{remote}/shards/{shard.name}.tmp-999", b"half a shard")
    again = generate(CONFIG, url, progress=False)
    assert again.built_shards == 1 and fs.cat_file(f"{remote}/shards/{shard.name}") == shard.read_bytes()
    assert not [p for p in fs.ls(f"{remote}/shards", detail=False) if ".tmp-" in p]
    fs.rm(f"/{tmp_path.name}", recursive=True)


@pytest.mark.slow
def test_a_worker_killed_mid_task_still_yields_the_complete_dataset(local_run, tmp_path):
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        killed = {}

        def kill_one_busy_worker():
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline and not killed:
                busy = [addr for addr, keys in client.processing().items() if keys]
                done = list((tmp_path / "synthetic").rglob("shards/*.npz"))
                if busy and done:                     # a task is running and one has finished before it
                    pids = client.run(os.getpid)
                    killed["worker"], killed["pid"] = busy[0], pids[busy[0]]
                    os.kill(pids[busy[0]], signal.SIGKILL)
                time.sleep(0.2)

        watcher = threading.Thread(target=kill_one_busy_worker, daemon=True)
        watcher.start()
        report = generate(CONFIG, tmp_path, progress=False, executor=Executor("dask", scheduler=cluster.scheduler_address))
        watcher.join(timeout=5)
    assert killed, "no worker was busy long enough to be killed"
    root = report.path
    assert validate_dataset(root) == [] and _hash(root) == _hash(local_run)
    assert not [p for p in (root / "shards").iterdir() if ".tmp-" in p.name]


@pytest.mark.slow
def test_two_gloo_processes_train_what_one_does_and_write_once(small_dataset, tmp_path):
    """``torchrun --nproc-per-node 2 cli.py train`` (gloo) against one process on the same data and
    config: the same loss curve and validation metrics up to float rounding, one set of files."""
    import subprocess
    import sys
    from pathlib import Path

    import numpy as np

    config = tmp_path / "tiny.json"
    config.write_text(json.dumps(dict(batch_size=8, queries=64, epochs=2, warmup_epochs=1, val_every=1, val_frames=4,
                                      val_queries=100)))
    repo = Path(__file__).resolve().parents[1]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    runs = {}
    for name, launcher in (("one", [sys.executable]),
                           ("two", [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2"])):
        out = tmp_path / name
        done = subprocess.run(launcher + [str(repo / "cli.py"), "train", "--data", str(small_dataset), "--config",
                                          str(config), "--out", str(out), "--quiet"],
                              capture_output=True, text=True, env=env, cwd=repo, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]
        runs[name] = json.loads((out / "training.json").read_text())
        assert sorted(p.name for p in out.iterdir()) == ["best.pt", "last.pt", "log.csv", "training.json"]
        assert len((out / "log.csv").read_text().splitlines()) == 1 + 2          # a header, one row per epoch
        assert done.stdout.count("best.pt") == 1                                    # printed by rank 0 alone
    one, two = runs["one"], runs["two"]
    assert two["processes"] == 2 and one["processes"] == 1 and one["steps"] == two["steps"]
    for a, b in zip(one["history"], two["history"]):
        for key in ("loss", "val_loss", "val_mae", "val_sign_accuracy"):
            np.testing.assert_allclose(b[key], a[key], rtol=1e-5, atol=1e-7, err_msg=key)


@pytest.mark.slow
def test_generate_bench_runs_the_executors_side_by_side():
    from benchmark.profilers.generate import CMU_PROTOCOL_SAMPLES, run_generate_bench

    result = run_generate_bench(GenerateConfig(sequences=3, frames_per_sequence=1, queries=500, split_ratios=(0.4, 0.3, 0.3),
                                               split_by="sequence"))
    runs = result["runs"]
    assert [r["executor"] for r in runs] == ["local, 1 process", "local, 2 processes", "dask, LocalCluster of 2 workers"]
    assert all(r["samples"] == 15 and r["content_hash"] == runs[0]["content_hash"] for r in runs)
    assert abs(sum(runs[0]["stage_fraction"].values()) - 1) < 1e-9
    core = runs[0]["core_s_per_sample"]
    assert runs[0]["samples_per_core_s"] == pytest.approx(1.0 / core)
    assert result["cmu_protocol"]["core_hours"] == pytest.approx(CMU_PROTOCOL_SAMPLES * core / 3600)
