"""The streaming track: contiguous sets, the stateful interface through the harness, the motion
metrics on methods whose answer is known, and the stream command's records and table."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from baselines.base import SDFMethod
from baselines.registry import make_method
from benchmark.harness.runner import Isolation, WorkerMethod
from benchmark.harness.timing import PerfCounterClock
from benchmark.stream_truth import LAG_SHIFTS, motion_truth, surface_speed
from benchmark.streaming import replay, stream_metrics
from core.errors import UserError
from core.files import file_sha256
from dataset.reader import read_card, read_manifest
from dataset.streams import load_stream
from dataset.validate import validate_dataset
from generators.ground_truth import MeshSDF
from generators.plan import STREAM_FPS, GenerateConfig, contiguous_frames

STREAM = dict(sequences=8, stream_frames=12, variants=1, queries=300, shard_size=16, split_ratios=(0.0, 0.5, 0.5),
              observations=("ideal", "tof-1"))


@pytest.fixture(scope="module")
def stream_dataset(tmp_path_factory):
    from generators.pipeline import generate

    return generate(GenerateConfig(**STREAM), tmp_path_factory.mktemp("stream"), workers=1, progress=False).path


@pytest.fixture(scope="module")
def test_stream(stream_dataset):
    return load_stream(stream_dataset, "test", "tof-1", queries=200)


@pytest.fixture(scope="module")
def truth(test_stream):
    return motion_truth(test_stream)


@pytest.mark.slow
def test_a_contiguous_set_holds_consecutive_frames_at_30_hz_with_one_shape_per_take(stream_dataset):
    assert validate_dataset(stream_dataset) == []
    assert read_card(stream_dataset)["config"]["stream_frames"] == 12
    rows = read_manifest(stream_dataset, ["sequence_id", "frame_index", "time_s", "shape", "split"])
    by_take: dict[str, list] = {}
    for seq, frame, t, shape in zip(rows["sequence_id"], rows["frame_index"], rows["time_s"], rows["shape"]):
        by_take.setdefault(seq, []).append((frame, t, tuple(shape)))
    assert len(by_take) == 8
    for frames in by_take.values():
        frames.sort()
        assert len(frames) == 12
        assert np.all(np.diff([f for f, _, _ in frames]) == 1)                    # the procedural clips are 30 Hz
        assert np.allclose(np.diff([t for _, t, _ in frames]), 1 / STREAM_FPS)
        assert len({s for _, _, s in frames}) == 1                                 # the shape is the take's


def test_contiguous_frames_resample_any_frame_rate_to_30_hz():
    rng = np.random.default_rng(0)
    assert np.all(np.diff(contiguous_frames(1200, 120.0, 10, rng)) == 4)
    frames = contiguous_frames(1000, 100.0, 12, rng)                               # 100 Hz: the nearest frames
    assert np.all(np.abs(frames - frames[0] - np.arange(12) * 100 / 30) <= 1.0)   # each within half a frame of its instant
    assert list(contiguous_frames(5, 30.0, 10, rng)) == [0, 1, 2, 3, 4]            # shorter clip: all of it
    with pytest.raises(UserError, match="stream-frames"):
        GenerateConfig(stream_frames=1)


def test_a_set_of_separate_frames_is_refused_by_the_streaming_track(small_dataset):
    with pytest.raises(UserError, match="--stream-frames"):
        load_stream(small_dataset, "test", "ideal")


def test_takes_are_in_time_order(test_stream):
    assert len(test_stream.takes) == 4
    for take in test_stream.takes:
        assert np.all(np.diff(take.times) > 0) and take.times[0] == 0
        assert len({test_stream.data.sequence_ids[r] for r in take.frames}) == 1


class Delayed(SDFMethod):
    """The exact field of the body ``delay`` frames ago (an oracle that lags by construction)."""

    name = "delayed"
    inputs = frozenset({"mesh"})

    def __init__(self, delay: int = 1, device: str = "cpu") -> None:
        super().__init__(device)
        self.delay = delay
        self.meshes: list = []

    def reset(self) -> None:
        self.meshes = []

    def prepare(self, obs):
        return MeshSDF(obs.mesh.vertices, obs.mesh.faces, check=False)

    def update(self, obs, t):
        self.meshes.append(self.prepare(obs))
        return self.meshes[max(0, len(self.meshes) - 1 - self.delay)]

    def query(self, state, points):
        return state(points).astype(np.float32)


def test_the_lag_is_the_delay_and_an_exact_field_leaves_no_ghost_and_no_jitter(test_stream, truth):
    exact = stream_metrics(replay(Delayed(0), test_stream, truth, PerfCounterClock()), test_stream, truth)
    assert exact["motion"]["lag"]["lag_frames"] == 0
    assert exact["motion"]["lag"]["mae"][LAG_SHIFTS.index(0)] < 1e-6
    assert exact["motion"]["ghost"]["ghost_volume_l"] == 0.0
    assert exact["motion"]["jitter"]["jitter_m"] < 1e-6
    late = stream_metrics(replay(Delayed(2), test_stream, truth, PerfCounterClock()), test_stream, truth)
    assert late["motion"]["lag"]["lag_frames"] == 2
    assert late["motion"]["lag"]["lag_ms"] == pytest.approx(2000 / 30)
    assert late["motion"]["ghost"]["ghost_volume_l"] > 0                         # it still holds where the body was
    assert late["metrics"]["overall"]["mae"] > exact["metrics"]["overall"]["mae"]


def test_the_speed_of_a_rigidly_moved_surface_is_its_displacement_over_time(test_stream):
    data = test_stream.data
    a = MeshSDF(data.vertices[0], data.faces, check=False)
    b = MeshSDF(data.vertices[0] + np.array([0.03, 0.0, 0.04], np.float32), data.faces, check=False)
    _, closest = a.signed_with_closest(data.query_points[0])
    assert np.allclose(surface_speed([a, b], 0, 1, closest, 0.1), 0.5, atol=1e-5)


def test_every_method_runs_on_a_stream_unchanged_and_the_harness_channel_carries_reset_and_update(test_stream, truth):
    local = replay(make_method("capsules19"), test_stream, truth, PerfCounterClock())
    with WorkerMethod("capsules19", None, "cpu", Isolation("process")) as remote:
        far = replay(remote, test_stream, truth, PerfCounterClock())
    assert np.array_equal(local.pred, far.pred)
    one = make_method("capsules19")
    obs = test_stream.data.observation(3, one.inputs)
    assert np.array_equal(one.query(one.update(obs, 0.1), test_stream.data.query_points[3]),
                          one.query(one.prepare(obs), test_stream.data.query_points[3]))


@dataclass
class _Sphere:
    centre: np.ndarray
    radius: float = 0.15


def _sphere_frame(centre: np.ndarray, radius: float = 0.15):
    """An observation of a sphere by one camera 2 m in front of it: the points of its visible half."""
    from core.types import Camera, CameraModel, Observation

    model = CameraModel("test", "tof", 320, 288, 250.0, 250.0, 160.0, 144.0, 0.3, 5.0)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])      # columns x, y (down), z (along +y)
    pose[:3, 3] = [0.0, -2.0, 1.0]
    rng = np.random.default_rng(1)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 1] < -0.2][:2048]                                            # the half facing the camera
    points = (centre + radius * d).astype(np.float32)
    return Observation(surface_points=points, cameras=(Camera(pose, model),))


def test_the_tsdf_fusion_finds_a_seen_surface_within_a_voxel_and_clears_where_it_has_gone():
    fusion = make_method("tsdf-fusion")
    centre = np.array([0.0, 0.0, 1.0])
    front = (centre + np.array([[0.0, -0.25, 0.0], [0.0, -0.17, 0.0], [0.3, 0.0, 0.0]])).astype(np.float32)
    for frame in range(5):
        state = fusion.update(_sphere_frame(centre), frame / 30)
    d = fusion.query(state, front)
    assert np.allclose(d, [0.10, 0.02, 0.15], atol=0.02)                     # within a voxel of the truth
    assert fusion.query(state, centre[None].astype(np.float32) + [[0, -0.11, 0]])[0] < 0
    moved = centre + np.array([0.5, 0.0, 0.0])
    for frame in range(5, 20):
        state = fusion.update(_sphere_frame(moved), frame / 30)
    assert fusion.query(state, centre[None].astype(np.float32) + [[0, -0.11, 0]])[0] > 0.1    # the ghost is gone
    assert fusion.query(state, moved[None].astype(np.float32) + [[0, -0.11, 0]])[0] < 0
    with pytest.raises(ValueError, match="camera"):
        fusion.prepare(type(_sphere_frame(centre))(surface_points=np.zeros((5, 3), np.float32)))


def test_the_distance_transform_is_scipys():
    from scipy.ndimage import distance_transform_edt

    from baselines.tsdf_kernels import squared_distances

    rng = np.random.default_rng(0)
    sites = rng.random((17, 9, 23)) < 0.02
    sites[3, 4, 5] = True
    assert np.allclose(squared_distances(sites), distance_transform_edt(~sites) ** 2, atol=1e-9)
    assert np.isinf(squared_distances(np.zeros((3, 4, 5), bool))).all()


def _rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_remembered_points_move_with_the_keypoints(test_stream):
    from baselines.skelshell.features import Skeleton
    from baselines.skelshell.temporal import BodyPoints

    data = test_stream.data
    keypoints, points = np.asarray(data.keypoints[0], np.float64), np.asarray(data.surface_points[0])
    bones = Skeleton.of(keypoints)
    stored = BodyPoints.of(points, bones, 0.0)
    assert np.allclose(stored.in_world(bones), points, atol=1e-5)
    turn, shift = _rotation_z(0.7), np.array([0.3, -0.2, 0.05])
    moved = stored.in_world(Skeleton.of(keypoints @ turn.T + shift))
    assert np.allclose(moved, points @ turn.T + shift, atol=1e-4)                 # a rigid motion moves them rigidly


def test_a_remembered_point_a_camera_sees_through_is_dropped():
    from baselines.skelshell.features import depth_map
    from baselines.skelshell.temporal import seen_through

    obs = _sphere_frame(np.array([0.0, 0.0, 1.0]))
    maps = tuple(depth_map(obs.surface_points, c.pose, c.model) for c in obs.cameras)
    candidates = np.array([[0.0, -0.6, 1.0],                  # in front of the measured surface: free space
                           [0.0, 0.2, 1.0],                   # behind the sphere: occluded, kept
                           [0.9, 0.0, 1.0]], np.float32)      # in view, no person in its cell or around: free
    assert list(seen_through(candidates, maps, 0.03)) == [True, False, True]


def test_the_temporal_network_starts_as_its_parent():
    import torch

    from baselines.skelshell.model import NetConfig, SkelShellNet
    from baselines.skelshell.temporal import MEMORY_FEATURES
    from baselines.skelshell.temporal_train import widened
    from baselines.skelshell.train import FeatureTable

    torch.manual_seed(0)
    parent = SkelShellNet(NetConfig(4, (16, 16)))
    for p in parent.parameters():
        torch.nn.init.normal_(p, std=0.3)
    nq = parent.config.query_inputs
    rng = np.random.default_rng(0)
    base = rng.normal(size=(50, parent.config.inputs)).astype(np.float32)
    extra = rng.normal(size=(50, MEMORY_FEATURES)).astype(np.float32)
    rows = np.concatenate([base[:, :nq], extra, base[:, nq:]], axis=1)
    nearest, capsule = rng.random(50).astype(np.float32), rng.normal(size=50).astype(np.float32)
    child = widened(parent, FeatureTable(rows, nearest, capsule, np.zeros(50, np.float32)))
    with torch.no_grad():
        a = parent(torch.from_numpy(base), torch.from_numpy(nearest), torch.from_numpy(capsule))
        b = child(torch.from_numpy(rows), torch.from_numpy(nearest), torch.from_numpy(capsule))
    assert torch.allclose(a, b, atol=1e-6)
    assert child.config.memory_features == MEMORY_FEATURES


@pytest.mark.slow
def test_stream_records_obey_their_schema_and_render(stream_dataset, tmp_path):
    from cli import main
    from leaderboard.streaming import read_stream_records, streaming_markdown

    out, md = tmp_path / "streaming", tmp_path / "streaming.md"
    code = main(["stream", "--data", str(stream_dataset), "--public-split", "--method", "capsules19,tsdf-fusion,skelshell-tof1,"
                 "skelshell-temporal-tof1", "--observation",
                 "ideal,tof-1", "--queries", "200", "--out", str(out), "--markdown", str(md), "--isolation", "process",
                 "--quiet"])
    assert code == 0
    records = read_stream_records(out)
    assert {(r["dataset"]["observation"], r["method"]["name"], r["status"]) for r in records} == {
        (p, m, "ok") for p in ("ideal", "tof-1") for m in ("capsules19", "skelshell-tof1", "skelshell-temporal-tof1")
    } | {("tof-1", "tsdf-fusion", "ok"), ("ideal", "tsdf-fusion", "failed")}    # no cameras to fuse under ideal
    temporal = [r for r in records if r["method"]["name"] == "skelshell-temporal-tof1"]
    assert all(r["against_parent"]["parent"] == "skelshell-tof1" for r in temporal)
    ok = next(r for r in records if r["method"]["name"] == "tsdf-fusion" and r["status"] == "ok")
    assert ok["calibration"]["variant"] in ("global", "per_band")
    assert ok["separation_m"]["1.6"] == pytest.approx(ok["calibration"]["margin_m"] + 1.6e-3 * ok["timing"]["latency_ms"])
    assert ok["metrics"]["visibility"]["observed"]["count"] + ok["metrics"]["visibility"]["occluded"]["count"] == \
        ok["metrics"]["overall"]["count"]
    text = md.read_text()
    assert text == streaming_markdown(records)
    assert "## `tof-1`" in text and "`tsdf-fusion`" in text and "failed:" in text and "per-frame parent" in text
    assert main(["stream", "--render-only", "--out", str(out), "--markdown", str(tmp_path / "again.md")]) == 0
    assert (tmp_path / "again.md").read_text() == text
    assert (tmp_path / "streaming-margin-latency-tof-1.png").stat().st_size > 1000 and "margin-latency-tof-1.png" in text

    # the leaderboard recomputes every figure from the answers beside each record, and shows only what verifies
    from benchmark.harness.signature import signed
    from leaderboard.build import build_leaderboard

    built = build_leaderboard(out, [stream_dataset], tmp_path / "site")
    assert len(built.rendered) == 7 and [p.name for p, _ in built.skipped] == ["tsdf-fusion.json"]   # it failed
    board = built.markdown.read_text()
    assert "## Streaming: synthetic" in board and "observed by tof-1, public split (not ranked)" in board
    path = out / "tof-1" / "capsules19.json"
    honest = json.loads(path.read_text())
    edited = {**honest, "metrics": {**honest["metrics"], "overall": {**honest["metrics"]["overall"], "mae": 0.001}}}
    path.write_text(json.dumps(signed(edited)))                   # signed as the harness would: the figure is recomputed
    built = build_leaderboard(out, [stream_dataset], tmp_path / "site")
    assert (path, ) == tuple(p for p, _ in built.skipped if p.name == "capsules19.json")
    assert "metrics.overall.mae: record 0.001" in dict(built.skipped)[path]
    other = out / "tof-1" / "skelshell-tof1.npz"                  # another method's answers, named by their sha256
    path.with_suffix(".npz").write_bytes(other.read_bytes())
    swapped = {**honest, "predictions": {**honest["predictions"], "sha256": file_sha256(other)}}
    path.write_text(json.dumps(signed(swapped)))
    built = build_leaderboard(out, [stream_dataset], tmp_path / "site")
    assert "recomputed" in dict(built.skipped)[path]


@pytest.mark.slow
def test_a_stream_scores_on_a_withheld_draw_of_val_and_test_takes_beside_the_contiguous_set(stream_dataset, tmp_path):
    from cli import main
    from dataset.reader import read_card
    from leaderboard.streaming import read_stream_records, streaming_markdown

    out, draws = tmp_path / "streaming", tmp_path / "draws"
    assert main(["stream", "--data", str(stream_dataset), "--method", "capsules19", "--observation", "ideal",
                 "--draw-sequences", "8", "--draw-dir", str(draws), "--queries", "100", "--out", str(out),
                 "--quiet"]) == 0
    (record,) = read_stream_records(out)
    draw, card = record["draw"], read_card(stream_dataset)
    assert draw["kind"] == "withheld" and draw["seed"] not in (None, card["config"]["seed"])
    drawn = read_card(draws / f"seed-{draw['seed']}" / card["name"] / card["version"])
    assert drawn["content_hash"] == record["dataset"]["content_hash"] != card["content_hash"]
    assert drawn["config"]["stream_frames"] == card["config"]["stream_frames"]      # contiguous takes, drawn anew
    assert record["status"] == "ok" and f"withheld draw (seed {draw['seed']})" in streaming_markdown([record])
    assert main(["stream", "--data", str(stream_dataset), "--method", "capsules19", "--split", "val",
                 "--out", str(out), "--quiet"]) == 2                     # the splits of a withheld draw are fixed


def test_the_committed_streaming_page_is_rendered_from_the_committed_records():
    from pathlib import Path

    from leaderboard.streaming import picture_names, read_stream_records, streaming_markdown

    root = Path(__file__).resolve().parent.parent
    records = read_stream_records(root / "leaderboard" / "streaming")
    assert records, "no committed streaming records"
    assert (root / "docs" / "results" / "streaming.md").read_text() == streaming_markdown(records)
    for name in picture_names(records).values():
        assert (root / "docs" / "results" / name).exists()
    for r in records:
        assert json.loads(json.dumps(r)) == r


def test_a_temporal_checkpoint_is_not_exported_as_one_frame_graph(tmp_path):
    from baselines.exports import export_graph, find_checkpoint

    with pytest.raises(UserError, match="temporal SkelShell"):
        export_graph(find_checkpoint("skelshell-temporal-tof1"), "onnx", tmp_path / "t.onnx")
    with pytest.raises(UserError, match="memory features|temporal"):
        make_method("skelshell-temporal-tof1", {"checkpoint": "skelshell-tof1.pt"})
