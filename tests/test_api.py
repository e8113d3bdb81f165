"""The Python API on a real generated dataset: open (validated), manifest as pandas, samples
as numpy, a method's view of a sample, a PyTorch Dataset; and the README's example, run as written."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from core.errors import UserError
from dataset.reader import open_dataset
from generators import protocol_version

ROOT = Path(__file__).resolve().parent.parent


def test_a_dataset_opens_validated_with_its_manifest_as_a_dataframe(small_dataset, tmp_path):
    import pandas as pd

    ds = open_dataset(small_dataset)
    manifest = ds.manifest()
    assert isinstance(manifest, pd.DataFrame) and len(manifest) == len(ds) == 45
    assert {"sample_id", "split", "subject", "shard", "row", "pose"} <= set(manifest.columns)
    assert ds.splits == ("train", "val", "test") and "tof-1" in ds.observations
    assert manifest.groupby("split")["subject"].nunique().to_dict() == {"train": 1, "val": 1, "test": 1}
    with pytest.raises(UserError, match="not a dataset directory"):
        open_dataset(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    for f in small_dataset.iterdir():
        (broken / f.name).symlink_to(f)
    (broken / "faces.npy").unlink()
    (broken / "faces.npy").write_bytes((small_dataset / "faces.npy").read_bytes()[:-8])
    with pytest.raises(UserError, match="fails validation"):
        open_dataset(broken)


def test_samples_are_the_stored_arrays_under_each_profile(small_dataset):
    ds = open_dataset(small_dataset, validate=False)
    test = list(ds.samples("test", observation="tof-1"))
    assert [s["sample_id"] for s in test] == [ds.manifest()["sample_id"][i] for i in ds.indices("test")]
    s = test[0]
    with np.load(small_dataset / "shards" / f"{ds.manifest()['shard'][ds.indices('test')[0]]}.npz") as z:
        row = ds.manifest()["row"][ds.indices("test")[0]]
        np.testing.assert_array_equal(s["surface_points"], z["tof-1/surface_points"][row])
        np.testing.assert_array_equal(s["sdf"], z["sdf"][row])
    assert s["keypoints"].shape == (32, 3) and s["camera_poses"].shape == (1, 4, 4) and s["vertices"].dtype == np.float32
    ideal = ds.sample(s["sample_id"])
    assert "camera_poses" not in ideal and (ideal["keypoint_confidence"] == 1).all()
    assert not np.array_equal(ideal["surface_points"], s["surface_points"])
    assert "vertices" not in next(ds.samples("train"))            # train stores no meshes by default
    obs = ds.observation(s, frozenset({"keypoints", "surface_points", "cameras"}))
    assert obs.mesh is None and len(obs.cameras) == 1 and obs.cameras[0].model.name == "azure-kinect-nfov"
    with pytest.raises(UserError, match="no observation 'lidar'"):
        next(ds.samples("test", observation="lidar"))
    with pytest.raises(UserError, match="no sample"):
        ds.sample("nope")


def test_the_torch_dataset_batches_and_redraws_queries_per_epoch(small_dataset):
    ds = open_dataset(small_dataset, validate=False)
    train = ds.torch("train", observation="tof-2", queries=100, seed=3)
    assert len(train) == 15
    batch = next(iter(torch.utils.data.DataLoader(train, batch_size=4)))
    assert batch["query_points"].shape == (4, 100, 3) and batch["sdf"].shape == (4, 100)
    assert batch["keypoints"].shape == (4, 32, 3) and batch["query_stratum"].dtype == torch.int64
    assert len(batch["sample_id"]) == 4
    first = train[0]["query_points"]
    assert torch.equal(first, ds.torch("train", observation="tof-2", queries=100, seed=3)[0]["query_points"])
    train.set_epoch(1)
    assert not torch.equal(first, train[0]["query_points"])
    stored = ds.sample(train[0]["sample_id"])["query_points"]
    assert all((stored == q.numpy()).all(1).any() for q in train[0]["query_points"])   # drawn from the stored
    assert ds.torch("val")[0]["sdf"].shape == (600,)
    with pytest.raises(UserError, match="queries must be between"):
        ds.torch("train", queries=10_000)


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    match = re.search(r"<!-- python-api-example[^>]*-->\n```python\n(.*?)```", text, re.S)
    assert match, "README.md lost its Python API example"
    return match.group(1)


@pytest.mark.slow
def test_the_readme_python_example_runs_as_written(small_dataset, tmp_path):
    (tmp_path / "data" / "synthetic").mkdir(parents=True)
    (tmp_path / "data" / "synthetic" / protocol_version("synthetic")).symlink_to(small_dataset)
    script = tmp_path / "example.py"
    script.write_text(_readme_example())
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"Dataset(synthetic {protocol_version('synthetic')}, 45 samples" in r.stdout
    mae = float(re.search(r"MAE ([\d.]+) mm", r.stdout).group(1))
    assert 0 < mae < 200
    losses = [float(x) for x in re.findall(r"epoch \d: L1 ([\d.]+) m", r.stdout)]
    assert len(losses) == 3 and all(np.isfinite(losses))


def test_a_manifest_that_points_outside_the_dataset_is_refused(small_dataset, tmp_path):
    """A reader opens only ``shards/<split>-<NNNNN>.npz`` of its own folder: a manifest edited to
    name ``../../somewhere`` gives one line, and nothing outside is read."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    copy = tmp_path / "ds"
    shutil.copytree(small_dataset, copy)
    table = pq.read_table(copy / "manifest.parquet")
    shards = table.column("shard").to_pylist()
    outside = tmp_path / "outside.npz"
    shutil.copy(copy / "shards" / f"{shards[0]}.npz", outside)
    shards[0] = "../../outside"
    pq.write_table(table.set_column(table.schema.get_field_index("shard"), "shard", pa.array(shards)),
                   copy / "manifest.parquet")
    first = table.column("sample_id")[0].as_py()
    with pytest.raises(UserError, match="names a shard '../../outside'"):
        open_dataset(copy, validate=False).sample(first)
    r = subprocess.run([sys.executable, str(ROOT / "cli.py"), "show", "--data", str(copy), "--sample", first,
                        "--out", str(tmp_path / "x.png")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and "names a shard" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.png").exists()
