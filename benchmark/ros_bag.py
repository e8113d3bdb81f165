"""The inputs of an evaluation as a ROS 2 bag (``export-queries --bag``), written and read with
``rosbags`` (pure Python: no ROS install), so that a ROS stack (nvblox, MoveIt, a node of one's
own) can replay the frames and answer the queries; ``evaluate --predictions`` then scores its
answers against the queries file written beside the bag.

One message per topic per frame, in the queries file's frame order, every one in frame
``world`` (z up, metres), stamped at the frame's time: a take's frames (one sequence, one shape
variant: one body) at ``frame_index / fps`` from its start, takes one after another,
:data:`SEQUENCE_GAP_S` apart.

* ``/tf`` (``tf2_msgs/TFMessage``): ``world`` -> ``camera_<k>`` for each camera of the profile
  (OpenCV axes: x right, y down, z along the optical axis); none under ``ideal``;
* ``/humansdf/points`` (``sensor_msgs/PointCloud2``, x y z float32): the observed surface
  points, the profile's cameras merged as the dataset stores them (it keeps no per-camera split);
* ``/humansdf/keypoints`` (``PointCloud2``, x y z confidence float32): the 32 estimated keypoints
  in the order of ``docs/ARCHITECTURE.md``, NaN where the estimator gave none;
* ``/humansdf/queries`` (``PointCloud2``, x y z float32): the points whose SDF is asked, in the
  order the predictions answer them;
* ``/humansdf/sample`` (``std_msgs/String``): the frame's sample id. The bag plays in time order,
  take after take; row ``f`` of the predictions answers the frame whose id is ``sample_ids[f]`` of
  the queries file.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from core.errors import UserError

SEQUENCE_GAP_S = 1.0
TOPICS = ("/tf", "/humansdf/points", "/humansdf/keypoints", "/humansdf/queries", "/humansdf/sample")


def _typestore():
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise UserError("ROS 2 bags need the rosbags package: pip install 'humansdf-bench[robot]'") from None
    return get_typestore(Stores.ROS2_HUMBLE)


def frame_times(takes: list[str], frame_indices: list[int], fps: float) -> np.ndarray:
    """``(F,)`` seconds: each frame at ``frame_index / fps`` from its take's start, the takes (in
    their first appearance's order) one after another, :data:`SEQUENCE_GAP_S` apart."""
    if fps <= 0:
        raise UserError(f"--fps must be positive, got {fps}")
    length: dict[str, float] = {}                      # each take's last frame, in first-appearance order
    for s, f in zip(takes, frame_indices):
        length[s] = max(length.get(s, 0.0), f / fps)
    starts, end = {}, 0.0
    for s, last in length.items():
        starts[s], end = end, end + last + SEQUENCE_GAP_S
    return np.array([starts[s] + f / fps for s, f in zip(takes, frame_indices)])


def _cloud(types, header, columns: dict[str, np.ndarray]):
    """A ``PointCloud2`` of float32 ``columns`` (name -> ``(n,)``), one row per point."""
    field = types["sensor_msgs/msg/PointField"]
    data = np.ascontiguousarray(np.stack(list(columns.values()), axis=1), np.float32)
    fields = [field(name=n, offset=4 * k, datatype=field.FLOAT32, count=1) for k, n in enumerate(columns)]
    return types["sensor_msgs/msg/PointCloud2"](header=header, height=1, width=len(data), fields=fields,
                                                 is_bigendian=False, point_step=4 * data.shape[1],
                                                 row_step=data.nbytes, data=data.view(np.uint8).reshape(-1),
                                                 is_dense=False)


def _transform(types, header, child: str, pose: np.ndarray):
    """``world`` -> ``child`` from a world-from-camera ``pose (4, 4)``."""
    x, y, z, w = Rotation.from_matrix(pose[:3, :3].astype(np.float64)).as_quat()
    t = pose[:3, 3].astype(np.float64)
    return types["geometry_msgs/msg/TransformStamped"](
        header=header, child_frame_id=child,
        transform=types["geometry_msgs/msg/Transform"](translation=types["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
                                                       rotation=types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)))


def write_bag(path: Path, arrays: dict[str, np.ndarray], times: np.ndarray) -> Path:
    """Write the queries-file ``arrays`` (:mod:`benchmark.offline`) as a ROS 2 bag (sqlite3) in the
    new directory ``path``, frame ``f`` stamped ``times[f]`` seconds."""
    store = _typestore()
    from rosbags.rosbag2 import Writer

    path = Path(path)
    if path.exists():
        raise UserError(f"--bag {path} exists: a bag is written into a new directory")
    types = store.types
    msgtypes = {"/tf": "tf2_msgs/msg/TFMessage", "/humansdf/sample": "std_msgs/msg/String",
                **{t: "sensor_msgs/msg/PointCloud2" for t in TOPICS[1:4]}}
    path.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))   # ours alone, beside the bag
    staging = scratch / path.name
    try:
        with Writer(staging, version=8) as writer:
            connections = {t: writer.add_connection(t, msgtypes[t], typestore=store) for t in TOPICS}
            for f, t in enumerate(times):
                ns = int(round(t * 1e9))
                stamp = types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
                header = types["std_msgs/msg/Header"](stamp=stamp, frame_id="world")
                kp = arrays["keypoints"][f]
                messages = {
                    "/tf": types["tf2_msgs/msg/TFMessage"](transforms=[
                        _transform(types, header, f"camera_{k}", pose) for k, pose in enumerate(arrays["camera_poses"][f])]),
                    "/humansdf/points": _cloud(types, header, dict(zip("xyz", arrays["surface_points"][f].T))),
                    "/humansdf/keypoints": _cloud(types, header, {**dict(zip("xyz", kp.T)),
                                                                  "confidence": arrays["keypoint_confidence"][f]}),
                    "/humansdf/queries": _cloud(types, header, dict(zip("xyz", arrays["query_points"][f].T))),
                    "/humansdf/sample": types["std_msgs/msg/String"](data=str(arrays["sample_ids"][f]))}
                for topic, message in messages.items():
                    writer.write(connections[topic], ns, store.serialize_cdr(message, msgtypes[topic]))
        staging.rename(path)                         # whole or not at all: an interrupted run leaves no half bag
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return path


def read_bag(path: Path) -> dict[str, list]:
    """Per topic of :data:`TOPICS`, its messages in order as ``(seconds, value)``: ``(n, k)``
    float32 arrays for the clouds (their fields as columns), ``{child: (4, 4)}`` for ``/tf``, the
    text of a ``String``."""
    store = _typestore()
    from rosbags.rosbag2 import Reader

    out: dict[str, list] = {t: [] for t in TOPICS}
    with Reader(Path(path)) as reader:
        for connection, ns, raw in reader.messages():
            msg = store.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == "/tf":
                poses = {}
                for tr in msg.transforms:
                    q, p = tr.transform.rotation, tr.transform.translation
                    pose = np.eye(4)
                    pose[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
                    pose[:3, 3] = [p.x, p.y, p.z]
                    poses[tr.child_frame_id] = pose
                out["/tf"].append((ns / 1e9, poses))
            elif connection.topic == "/humansdf/sample":
                out[connection.topic].append((ns / 1e9, msg.data))
            else:
                cloud = np.frombuffer(msg.data.tobytes(), np.float32).reshape(msg.width, len(msg.fields))
                out[connection.topic].append((ns / 1e9, cloud))
    return out
