"""Planning scenes: an IRB120 on a workbench, a person in front of it whose motion comes from a
motion source, and start and goal configurations on either side of the person.

World frame: z up, metres, the floor at z = 0; the robot's base stands on the bench top at
(0, 0, ``BENCH_HEIGHT``) facing +x. The person stands at distance ``d`` along +x (pelvis,
horizontally), facing the robot. Everything a scene holds is drawn from ``(seed, index)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.mesh_gt import ExactGT
from benchmark.planning.clearance import BENCH_HEIGHT, FieldClearance
from benchmark.planning.person import PersonTrack
from benchmark.planning.robot import JOINT_LIMITS, SphereModel
from core.errors import UserError
from core.shards import Shard, shard_path
from dataset.reader import read_manifest, require_dataset
from generators.bodies.base import BodyModel
from generators.motion.procedural import make_sequence
from generators.motion.skeleton import JOINT_INDEX
from generators.sampling import SurfaceSampler
from generators.shard_builder import place_on_floor

SURFACE_POINTS = 2048
# The paper's person raises an arm forward into the robot's path. The procedural library's
# ``raise_arm`` lifts it overhead, out of the way of an arm working at chest height; its
# ``reach_forward`` is the forward raise.
PERSON_MOTION = "reach_forward"


@dataclass(frozen=True)
class Scene:
    """One planning problem. ``base (4, 4)`` world from robot base; ``start``, ``goal`` ``(6,)`` rad."""

    index: int
    seed: int
    base: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    person: PersonTrack


def robot_base() -> np.ndarray:
    base = np.eye(4)
    base[2, 3] = BENCH_HEIGHT
    return base


def _facing(keypoints: np.ndarray) -> np.ndarray:
    """Horizontal unit forward direction of a body from its hips (left - right, crossed with up)."""
    across = keypoints[JOINT_INDEX["left_hip"]] - keypoints[JOINT_INDEX["right_hip"]]
    forward = np.cross(across, [0.0, 0.0, 1.0])
    forward[2] = 0.0
    return forward / np.linalg.norm(forward)


def _rigid(vertices_or_points: np.ndarray, rotation: np.ndarray, shift: np.ndarray) -> np.ndarray:
    return (vertices_or_points @ rotation.T + shift).astype(np.float32)


@dataclass(frozen=True)
class Placement:
    """Where the person stands: pelvis ``distance`` m in front of the robot's base and
    ``lateral`` m aside, facing the robot turned by ``yaw`` rad; frames shown ``seconds`` in
    all after ``delay`` seconds."""

    distance: float = 0.7
    lateral: float = 0.0
    yaw: float = 0.0
    delay: float = 0.0
    seconds: float = 2.0

    def transform(self, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(rotation (3, 3), shift (3,))`` that stand the first frame's ``keypoints (32, 3)`` there."""
        forward = _facing(keypoints)
        heading = np.pi - np.arctan2(forward[1], forward[0]) + self.yaw        # forward -> -x, towards the robot
        c, s = np.cos(heading), np.sin(heading)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pelvis = rotation @ keypoints[0]
        return rotation, np.array([self.distance - pelvis[0], self.lateral - pelvis[1], 0.0])

    def track(self, sequence_id: str, vertices: np.ndarray, keypoints: np.ndarray, surface: np.ndarray,
              faces: np.ndarray, placed: bool = False) -> PersonTrack:
        """The frames (world, standing on the floor; already moved there if ``placed``) as a
        :class:`PersonTrack` shown over ``seconds``."""
        if not placed:
            rotation, shift = self.transform(keypoints[0])
            vertices, keypoints, surface = (_rigid(a, rotation, shift) for a in (vertices, keypoints, surface))
        return PersonTrack(sequence_id=sequence_id, vertices=vertices, keypoints=keypoints,
                           surface_points=surface.astype(np.float32), faces=faces,
                           frame_period=self.seconds / max(len(vertices) - 1, 1), delay=self.delay)


def procedural_person(body: BodyModel, rng: np.random.Generator, placement: Placement, label: str = PERSON_MOTION,
                      frames: int = 10) -> PersonTrack:
    """A procedural clip of ``label`` from its start to the frame where a wrist comes nearest the
    robot (the arm raised into its workspace): ``frames`` frames of it (the paper's
    demonstration: 10 frames over ~2 s), placed by ``placement``."""
    motion = make_sequence(label, f"plan-{label}", "plan-subject", rng)
    shape = body.subject_shape(rng)
    batch = body.pose(motion.poses, motion.trans, np.tile(shape, (motion.num_frames, 1)))
    vertices, keypoints = place_on_floor(batch.vertices, batch.keypoints)
    rotation, shift = placement.transform(keypoints[0])
    keypoints = _rigid(keypoints, rotation, shift)
    wrists = keypoints[:, [JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]], :2]
    reach = int(np.argmin(np.linalg.norm(wrists, axis=-1).min(axis=1)))    # a wrist nearest the robot's axis
    chosen = np.round(np.linspace(0, reach, frames)).astype(int)
    vertices = _rigid(vertices[chosen], rotation, shift)
    surface = np.stack([SurfaceSampler(v, body.faces).sample(SURFACE_POINTS, rng).points for v in vertices])
    return placement.track(motion.sequence_id, vertices, keypoints[chosen], surface, body.faces, placed=True)


class DatasetPeople:
    """Sequences of a dataset split as people: each one's stored frames of shape variant 0, in
    frame order (the split must store meshes: val and test do)."""

    def __init__(self, root: Path, split: str = "test") -> None:
        self.root, self.split = require_dataset(Path(root)), split
        m = read_manifest(self.root, ["sequence_id", "split", "shape_variant", "frame_index", "shard", "row"])
        rows: dict[str, list] = {}
        for seq, sp, var, frame, shard, row in zip(*m.values()):
            if sp == split and var == 0:
                rows.setdefault(seq, []).append((frame, shard, row))
        if not rows:
            raise UserError(f"{self.root} has no {split} samples to take people from; choose another --split")
        self.sequences = {seq: sorted(r) for seq, r in sorted(rows.items())}
        self.faces = np.load(self.root / "faces.npy")

    def person(self, rng: np.random.Generator, placement: Placement) -> PersonTrack:
        sequence = list(self.sequences)[int(rng.integers(len(self.sequences)))]
        arrays: dict[str, list] = {"vertices": [], "keypoints": [], "surface_points": []}
        shards: dict[str, Shard] = {}                    # a sequence's frames share their shards: read each once
        for _, name, row in self.sequences[sequence]:
            if name not in shards:
                shards[name] = Shard(shard_path(self.root, name))
            stored = shards[name]
            if "vertices" not in stored:
                raise UserError(f"{name} stores no meshes, which scoring needs; take people from val or test")
            for key, rows in stored.arrays(arrays).items():
                arrays[key].append(rows[row])
        return placement.track(sequence, *(np.stack(arrays[k]) for k in arrays), self.faces)


def make_scene(body: BodyModel, seed: int, index: int, people: DatasetPeople | None = None,
               clearance: float = 0.03, attempts: int = 20) -> Scene:
    """Scene ``index`` of the family ``seed``: start and goal swing the arm from one side of
    the person to the other in front of their chest (J1 +-50..80 deg, the arm near its zero
    pose), the person 0.65-0.8 m away, up to 0.1 m aside, turned up to 15 deg, moving after
    1-4 s: raising an arm forward into the robot's path (:data:`PERSON_MOTION`), or a sequence of
    ``people`` drawn by the scene. A draw whose start or goal comes within ``clearance`` m of the
    person in some frame (by the exact ground truth) has no safe solution and is drawn again."""
    rng = np.random.default_rng([seed, index])
    spheres = SphereModel.covering()
    for _ in range(attempts):
        swing = np.radians(rng.uniform(50, 80))
        arm = np.radians([rng.uniform(0, 20), rng.uniform(-30, 0), 0.0, rng.uniform(30, 60), 0.0])
        start, goal = (np.clip(np.concatenate([[side * swing], arm]), JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
                       for side in (1.0, -1.0))
        placement = Placement(distance=rng.uniform(0.65, 0.8), lateral=rng.uniform(-0.1, 0.1),
                              yaw=np.radians(rng.uniform(-15, 15)), delay=rng.uniform(1.0, 4.0))
        person = people.person(rng, placement) if people else procedural_person(body, rng, placement)
        scene = Scene(index=index, seed=seed, base=robot_base(), start=start, goal=goal, person=person)
        truth = FieldClearance(ExactGT(), person, spheres, scene.base)
        if all(truth.sphere_clearance(np.stack([start, goal]), f).min() > clearance for f in range(person.num_frames)):
            return scene
    raise UserError(f"no solvable scene in {attempts} draws for seed {seed}, index {index}: the person stands "
                    "where the start or the goal is")
