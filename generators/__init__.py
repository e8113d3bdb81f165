"""Dataset generation: motion -> body model -> samplers -> exact ground truth -> shards.

The sample protocol is versioned per dataset (semver): a change that alters the bytes of a
dataset's samples bumps that dataset's version, and the dataset directory is named after it.
:data:`PROTOCOL_HISTORY` lists the changes, each with the datasets it altered (None: all), so
that a change to one motion source leaves the other datasets, and the checkpoints and results
made on them, where they were.
"""

PROTOCOL_HISTORY: tuple[tuple[str, frozenset[str] | None, str], ...] = (
    ("1.0.0", None, "first protocol"),
    ("1.1.0", None, "the frames of a sequence are distinct"),
    ("1.2.0", frozenset({"cmu-mocap", "hdm05-mocap", "cmu", "grab", "humaneva", "hdm05"}),
     "raw mocap: spine and neck chords follow the performer's; root displacement scaled to the body "
     "(raw mocap and AMASS on Anny)"),
    ("1.3.0", None,
     "leakage-free splits: procedural subjects perform several motion types and synthetic splits keep subjects "
     "whole (--split-by, recorded in the config); depth inside overlapping body parts measured to the union's "
     "boundary; content_hash covers the manifest, faces and config"),
    ("1.4.0", None,
     "the sensor track: every split's shards hold the observation profiles tof-1, tof-2, stereo-1 and tof-1-mono "
     "(depth cameras with occlusion and noise, estimated keypoints with confidence) beside ideal"),
    ("1.5.0", None,
     "ground truth and cameras on the suite's own compiled kernels (generators/mesh_bvh.py): exact integer winding "
     "numbers counted along rays, nearest triangles and buried regions from its BVH (where two triangles are equally "
     "near, or buried regions are found in another order, a depth inside overlapping parts can move: 2 values in "
     "27,000 of the test fixture, by up to 0.65 mm), a pixel's first hit by rasterising the pixel centres in float64 "
     "(pixels whose centre lies on a triangle's edge, which Embree's float32 test could miss: 4 of 45 tof-1 views of "
     "the fixture gained or lost up to 44 of some 28,000 pixels); the definitions and the noise model are unchanged"),
    ("1.6.0", None,
     "the depth inside overlapping parts is the definition's over every face: a face that shares a vertex with any "
     "buried face is cut, where 1.5.0 cut only those beside the buried regions it walked from the point's nearest "
     "triangle (and counted whole a face beside a buried region it never reached): 2 values in 14,700 of the test "
     "fixture went deeper, by 0.27 and 1.03 mm, each now equal to the brute-force union depth; the search is local "
     "and nearest first"),
    ("1.7.0", None,
     "the manifest gives each sample's instant (time_s, seconds: frame_index / the motion's frame rate), and "
     "--stream-frames N makes a contiguous set for the streaming track (N consecutive frames per sequence at 30 Hz, "
     "each shape variant fixed for its take, queries drawn per frame); the stored arrays of a set without it are "
     "unchanged"),
)
GENERATOR_VERSION = "0.9.0"


def protocol_version(dataset: str) -> str:
    """The protocol version of ``dataset``'s samples: the last change in :data:`PROTOCOL_HISTORY` that altered them."""
    return [version for version, datasets, _ in PROTOCOL_HISTORY if datasets is None or dataset in datasets][-1]
