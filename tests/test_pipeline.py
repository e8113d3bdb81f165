"""End-to-end generation on the real Anny body: determinism, resume, validation, CLI errors."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import igl
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import trimesh

from core.errors import UserError
from core.files import file_sha256, write_json, write_npz
from dataset.validate import validate_dataset
from generators import protocol_version
from generators.pipeline import generate
from generators.plan import GenerateConfig

ROOT = Path(__file__).resolve().parents[1]
CLI_SMALL = ["--sequences", "9", "--frames-per-sequence", "1", "--queries", "600", "--split-ratios", "0.6/0.2/0.2",
             "--shard-size", "4", "--quiet"]


def _card(path: Path) -> dict:
    return json.loads((path / "dataset.json").read_text())


def _cli(*args, **kw):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True, text=True, cwd=ROOT, **kw)


@pytest.mark.slow
def test_small_dataset_is_valid_and_complete(small_dataset, small_config):
    assert validate_dataset(small_dataset) == []
    card = _card(small_dataset)
    total = small_config.sequences * small_config.frames_per_sequence * small_config.variants
    assert sum(c["samples"] for c in card["counts"].values()) == total
    assert len(card["shards"]) > 3  # several shards per split (shard_size 4)
    m = pq.read_table(small_dataset / "manifest.parquet").to_pydict()
    assert sorted(set(m["shape_variant"])) == [0, 1, 2, 3, 4]
    with np.load(small_dataset / "shards" / "test-00000.npz") as z:
        assert z["query_points"].shape[1:] == (600, 3) and z["surface_points"].shape[1:] == (2048, 3)
        assert "vertices" in z.files
        # Bodies stand on the floor.
        assert abs(z["vertices"][:, :, 2].min()) < 1e-6
        # The stored SDF is the ground truth of the stored points on the stored mesh, checked with
        # other engines: trimesh's closest point for the distance, libigl's exact winding number
        # for the sign (inside overlapping parts the depth, to the union's boundary, may be larger).
        faces = np.load(small_dataset / "faces.npy")
        mesh = trimesh.Trimesh(z["vertices"][0].astype(np.float64), faces, process=False)
        q = z["query_points"][0].astype(np.float64)
        nearest = trimesh.proximity.closest_point(mesh, q)[1]
        inside = igl.winding_number(mesh.vertices, faces.astype(np.int64), q) > 0.5
        sdf = z["sdf"][0].astype(np.float64)
        np.testing.assert_array_equal(sdf < 0, inside)
        np.testing.assert_allclose(sdf[~inside], nearest[~inside], atol=2e-6)
        assert (-sdf[inside] >= nearest[inside] - 2e-6).all()
    with np.load(small_dataset / "shards" / "train-00000.npz") as z:
        assert "vertices" not in z.files
    assert 0.1 < card["statistics"]["fraction_within_1cm"] < 0.3


@pytest.mark.slow
def test_same_content_hash_with_two_workers(small_dataset, small_config, tmp_path):
    two = generate(small_config, tmp_path, workers=2, progress=False).path
    assert _card(two)["content_hash"] == _card(small_dataset)["content_hash"]
    for rel in _card(two)["shards"]:
        assert file_sha256(two / rel) == file_sha256(small_dataset / rel)


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_hash(small_dataset, tmp_path):
    args = ["generate", "--out", str(tmp_path), *CLI_SMALL]
    proc = subprocess.Popen([sys.executable, str(ROOT / "cli.py"), *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    shards = tmp_path / "synthetic" / protocol_version("synthetic") / "shards"
    root = tmp_path / "synthetic" / protocol_version("synthetic")
    deadline = time.time() + 300
    while time.time() < deadline and len(_receipts(root)) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished = {f"{n}.npz": (shards / f"{n}.npz").stat().st_mtime_ns for n in _receipts(root)}
    assert 2 <= len(finished) < len(_card(small_dataset)["shards"])
    assert not (root / "dataset.json").exists()
    # Only complete files are ever visible under a final name.
    for name in finished:
        with np.load(shards / name) as z:
            assert z["sdf"].shape[0] > 0
    done = _cli(*args)
    assert done.returncode == 0, done.stderr
    assert "Warp" not in done.stdout + done.stderr and "Kernel cache" not in done.stderr   # quiet by default
    assert _card(root)["content_hash"] == _card(small_dataset)["content_hash"]
    assert all(shards.joinpath(n).stat().st_mtime_ns == t for n, t in finished.items())  # not redone


def _receipts(root: Path) -> dict:
    """The shards an unfinished run has vouched for (progress.json), none while it is being written."""
    try:
        return json.loads((root / "progress.json").read_text())["shards"]
    except (OSError, ValueError, KeyError):
        return {}


def test_resume_rebuilds_a_shard_this_run_did_not_write(small_dataset, small_config, tmp_path):
    """An unfinished dataset holding a shard that is not the one this config's run wrote (here
    another split's shard copied over it) and a missing one: the rerun rebuilds both and gives
    the honest dataset, where it used to keep the foreign shard and validate."""
    root = _copy(small_dataset, tmp_path / "synthetic" / protocol_version("synthetic"))
    card = _card(root)
    (root / "dataset.json").unlink()                       # interrupted before the card
    (root / "progress.json").write_text(json.dumps({"config": small_config.to_dict(), "shards": {
        f.removeprefix("shards/").removesuffix(".npz"): d for f, d in card["shards"].items()}}))
    names = sorted((root / "shards").glob("*.npz"))
    names[0].unlink()
    names[1].write_bytes(names[2].read_bytes())            # a foreign shard under this run's name
    report = generate(small_config, tmp_path, workers=1, progress=False)
    assert report.built_shards == 2
    assert _card(root)["content_hash"] == card["content_hash"] and validate_dataset(root) == []


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_rerun_rebuilds_the_missing_and_damaged_shards_of_a_finished_dataset(small_dataset, small_config, tmp_path):
    """A finished dataset whose shard was deleted, and another byte-flipped, is not "nothing left
    to build": the rerun rebuilds those two, to the same bytes, and leaves the others alone."""
    root = _copy(small_dataset, tmp_path / "synthetic" / protocol_version("synthetic"))
    names = sorted((root / "shards").glob("*.npz"))
    names[0].unlink()
    flipped = bytearray(names[1].read_bytes())
    flipped[len(flipped) // 2] ^= 0xFF
    names[1].write_bytes(bytes(flipped))
    kept = {p.name: p.stat().st_mtime_ns for p in names[2:]}
    report = generate(small_config, tmp_path, workers=1, progress=False)
    assert report.built_shards == 2
    assert _card(root)["content_hash"] == _card(small_dataset)["content_hash"] and validate_dataset(root) == []
    assert all((root / "shards" / n).stat().st_mtime_ns == t for n, t in kept.items())


def test_validate_catches_a_corrupted_shard(small_dataset, tmp_path):
    ds = _copy(small_dataset, tmp_path / "ds")
    shard = ds / "shards" / "val-00000.npz"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    problems = validate_dataset(ds)
    assert any("val-00000.npz" in p and "sha256" in p for p in problems)
    assert _cli("validate", str(ds)).returncode == 1


def test_validate_catches_a_leaked_sequence(small_dataset, tmp_path):
    ds = _copy(small_dataset, tmp_path / "ds")
    table = pq.read_table(ds / "manifest.parquet")
    split = table.column("split").to_pylist()
    split[0] = "test" if split[0] != "test" else "train"
    pq.write_table(table.set_column(table.schema.get_field_index("split"), "split", pa.array(split)), ds / "manifest.parquet")
    problems = validate_dataset(ds)
    assert any("manifest.parquet: sha256 differs" in p for p in problems)
    assert any("split leakage: sequence" in p for p in problems)


def _rehash(ds: Path) -> None:
    """Make the card agree with an edited manifest, as a careless tool (or a cheat) would."""
    from generators.identity import content_hash, manifest_digest

    card = _card(ds)
    card["manifest_sha256"] = file_sha256(ds / "manifest.parquet")
    card["manifest_content_sha256"] = manifest_digest(pq.read_table(ds / "manifest.parquet"))
    card["content_hash"] = content_hash(card)
    write_json(ds / "dataset.json", card)


def test_tampered_splits_change_the_content_hash(small_dataset, tmp_path):
    """Moving a whole test subject into train keeps every shard, and changes the dataset's identity."""
    ds = _copy(small_dataset, tmp_path / "ds")
    table = pq.read_table(ds / "manifest.parquet")
    split = ["train" if s == "test" else s for s in table.column("split").to_pylist()]
    pq.write_table(table.set_column(table.schema.get_field_index("split"), "split", pa.array(split)), ds / "manifest.parquet")
    assert validate_dataset(ds)[0].startswith("manifest.parquet: sha256 differs")
    before = _card(ds)["content_hash"]
    _rehash(ds)
    assert _card(ds)["content_hash"] != before


def test_validate_catches_subject_leakage(small_dataset, tmp_path):
    ds = _copy(small_dataset, tmp_path / "ds")
    table = pq.read_table(ds / "manifest.parquet")
    rows = table.to_pydict()
    test_subject = next(sub for sub, sp in zip(rows["subject"], rows["split"]) if sp == "test")
    train_subject = next(sub for sub, sp in zip(rows["subject"], rows["split"]) if sp == "train")
    subject = [test_subject if s == train_subject else s for s in rows["subject"]]   # one performer, two splits
    pq.write_table(table.set_column(table.schema.get_field_index("subject"), "subject", pa.array(subject)),
                   ds / "manifest.parquet")
    _rehash(ds)
    assert validate_dataset(ds) == [f"subject leakage: subject {test_subject} is in several splits"]


def test_an_edited_card_config_fails_validation(small_dataset, tmp_path):
    ds = _copy(small_dataset, tmp_path / "ds")
    card = _card(ds)
    card["config"]["split_ratios"] = [0.9, 0.05, 0.05]
    write_json(ds / "dataset.json", card)
    assert validate_dataset(ds) == ["content_hash does not match the card's files and config (the card was edited)"]


@pytest.mark.parametrize("edit, message", [
    (lambda c: c["body_model"].update(licence="CC0, do what you like"), "body_model.licence"),
    (lambda c: c["motion_source"].update(licence="public domain"), "motion_source.licence"),
    (lambda c: c["statistics"].update(fraction_within_1cm=0.5), "statistics differ"),
    (lambda c: c.update(created="2099-01-01T00:00:00+00:00"), "not a past UTC time"),
    (lambda c: c.update(created="last Tuesday"), "not an ISO 8601 time"),
])
def test_edits_to_the_cards_own_statements_fail_validation(small_dataset, tmp_path, edit, message):
    """Licences, statistics and the creation time are not in the content hash: validate checks
    them against what the generator writes and the shards hold."""
    copy = _copy(small_dataset, tmp_path / "ds")
    card = _card(copy)
    edit(card)
    write_json(copy / "dataset.json", card)
    problems = validate_dataset(copy)
    assert len(problems) == 1 and message in problems[0], problems


def test_splits_are_by_subject_and_subjects_perform_several_motions(small_dataset):
    from dataset.validate import dataset_leakage

    report = dataset_leakage(small_dataset)
    assert report.split_by == "subject" and report.subjects_in_several_splits == ()
    assert report.test_sequences == 3 and report.test_pairs_seen_in_train == 0
    assert report.motion_types_per_subject == (3, 3)


def test_validate_catches_a_nan(small_dataset, tmp_path):
    ds = _copy(small_dataset, tmp_path / "ds")
    rel = "shards/train-00000.npz"
    with np.load(ds / rel) as z:
        arrays = {k: z[k].copy() for k in z.files}
    arrays["sdf"][0, 5] = np.nan
    card = _card(ds)
    card["shards"][rel] = write_npz(ds / rel, arrays)
    from generators.identity import content_hash

    card["content_hash"] = content_hash(card)
    write_json(ds / "dataset.json", card)
    problems = validate_dataset(ds)
    assert problems == ["train-00000: sdf holds 1 NaN/inf values"]


def test_other_config_in_the_same_directory_is_refused(small_dataset, small_config):
    other = GenerateConfig(**{**small_config.to_dict(), "split_ratios": (0.6, 0.2, 0.2), "queries": 700})
    with pytest.raises(UserError, match="another config"):
        generate(other, small_dataset.parents[1], progress=False)
    # A finished dataset rerun with its own config is left as it is.
    again = generate(small_config, small_dataset.parents[1], progress=False)
    assert again.built_shards == 0 and validate_dataset(small_dataset) == []


@pytest.mark.parametrize("args, message", [
    (["generate", "--dataset", "nope"], "unknown dataset"),
    (["generate", "--body", "smplx"], "unknown body model"),
    (["generate", "--workers", "0"], "--workers"),
    (["generate", "--queries", "-3"], "--queries"),
    (["generate", "--split-ratios", "0.5/0.5"], "TRAIN/VAL/TEST"),
    (["generate", "--split-by", "frame"], "--split-by"),
    (["generate", "--frobnicate"], "unrecognized arguments"),
    (["show", "/nonexistent/dir", "--out", "x.png"], "not a dataset directory"),
    (["bench", "nope"], "unknown benchmark"),
    (["generate", "--split-ratios", "nan/0.5/0.5"], "split ratios must be 3 non-negative numbers"),
    (["generate", "--frames-per-sequence", "0"], "--frames-per-sequence must be at least 1"),
    (["generate", "--seed", "-1"], "--seed must be a non-negative integer"),
    (["evaluate", "--method", "aabb", "--data", "/nonexistent", "--sizes", "-5", "--out", "r.json"], "--sizes"),
    (["evaluate", "--method", "aabb", "--data", "/nonexistent", "--sizes", "0", "--out", "r.json"], "--sizes"),
    (["plan", "--method", "aabb", "--margin", "-5", "--out", "p.json"], "--margin '-5'"),
    (["plan", "--method", "aabb", "--margin", "nan", "--out", "p.json"], "--margin 'nan'"),
])
@pytest.mark.slow
def test_cli_user_errors_exit_2_in_one_line(args, message, tmp_path):
    if args[0] == "generate":
        args = args + ["--out", str(tmp_path)]
    r = _cli(*args)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    if args[0] == "generate":
        assert list(tmp_path.iterdir()) == []          # refused before anything is written: no lock, no folder


@pytest.mark.slow
def test_cli_refuses_an_output_that_cannot_hold_the_results_before_any_work(tmp_path):
    existing = tmp_path / "a-file"
    existing.write_text("mine")
    for args, message in ((["generate", "--out", str(existing)], "give --out a folder you can write to"),
                          (["evaluate", "--method", "aabb,capsules19", "--data", "/nonexistent", "--out", str(existing)],
                           "with several methods --out is a directory"),
                          (["evaluate", "--method", "aabb", "--data", "/nonexistent", "--out", str(tmp_path / "r.json")],
                           "is a directory")):
        (tmp_path / "r.json").mkdir(exist_ok=True)
        r = _cli(*args)
        assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert existing.read_text() == "mine"


def test_cli_refuses_another_config_without_traceback(small_dataset):
    r = _cli("generate", "--out", str(small_dataset.parents[1]), "--sequences", "9", "--quiet")
    assert r.returncode == 2 and "another config" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_show_writes_a_picture(small_dataset, tmp_path):
    import matplotlib.image

    r = _cli("show", "--data", str(small_dataset), "--out", str(tmp_path / "s.png"))
    assert r.returncode == 0, r.stderr
    image = matplotlib.image.imread(tmp_path / "s.png")[..., :3]
    # The samples are drawn: not a blank canvas, and the SDF colour map's red and blue both appear.
    assert image.std() > 0.05
    assert ((image[..., 0] > 0.6) & (image[..., 2] < 0.4)).sum() > 100
    assert ((image[..., 2] > 0.6) & (image[..., 0] < 0.4)).sum() > 100
    r = _cli("show", str(small_dataset), "--sample", "nope", "--out", str(tmp_path / "t.png"))
    assert r.returncode == 2 and "no sample" in r.stderr


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie waiting to be reaped does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers follow their parent through prctl, on Linux")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_workers_stop_when_the_parent_is_killed(tmp_path, sig):
    """SIGTERM or SIGKILL to generate's parent ends its workers too: no shard is written after."""
    proc = subprocess.Popen([sys.executable, str(ROOT / "cli.py"), "generate", "--out", str(tmp_path), "--workers", "2",
                             *CLI_SMALL], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    shards = tmp_path / "synthetic" / protocol_version("synthetic") / "shards"
    deadline = time.time() + 300
    while time.time() < deadline and not list(shards.glob("*.npz")):
        time.sleep(0.05)
    workers = _children(proc.pid)
    assert workers, "the run has no worker processes"
    proc.send_signal(sig)
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "a worker outlived its parent"
    written = sorted(p.name for p in shards.glob("*.npz"))
    time.sleep(2)
    assert sorted(p.name for p in shards.glob("*.npz")) == written
