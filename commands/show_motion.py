"""``python cli.py show-motion``: its arguments and its handler."""

from __future__ import annotations

from pathlib import Path

from core.errors import UserError

NAME = "show-motion"
HELP = "draw mocap frames: the source skeleton beside the retargeted body"


def add_arguments(parser) -> None:
    parser.add_argument("file", help="a .bvh file, or an .amc file with --skeleton")
    parser.add_argument("--skeleton", help="the ASF skeleton of an AMC file")
    parser.add_argument("--frame-indices", "--frames", dest="frame_indices",
                        help="comma-separated frame indices (default: first, middle, last); --frames, elsewhere a count, "
                             "stays an alias here for one release")
    parser.add_argument("--fps", type=float, default=120.0, help="AMC frame rate (not stored in the file; CMU, HDM05: 120)")
    parser.add_argument("--keep-first", action="store_true", help="BVH: keep frame 0 (CMU's conversions start with a T-pose)")
    parser.add_argument("--body", default="anny")
    parser.add_argument("--out", required=True, help="PNG file to write")


def run(args) -> int:
    import numpy as np

    from generators.bodies import load_body_model
    from generators.motion.asf_amc import read_amc, read_asf
    from generators.motion.bvh import read_bvh
    from generators.motion.mocap import clip_ids, source_joint_positions, to_motion
    from generators.shard_builder import place_on_floor
    from pictures.samples import render_retarget

    path = Path(args.file)
    if path.suffix.lower() == ".bvh":
        clip = read_bvh(path, drop_first=not args.keep_first)
    elif path.suffix.lower() == ".amc":
        if not args.skeleton:
            raise UserError(f"{path} is an AMC motion: pass its ASF skeleton with --skeleton FILE")
        clip = read_amc(path, read_asf(Path(args.skeleton)), fps=args.fps)
    else:
        raise UserError(f"{path}: expected a .bvh or .amc file")
    frames = [int(f) for f in args.frame_indices.split(",")] if args.frame_indices else \
        list(np.linspace(0, clip.num_frames - 1, 3).astype(int))
    bad = [f for f in frames if not 0 <= f < clip.num_frames]
    if bad:
        raise UserError(f"--frame-indices {bad}: {path} has frames 0..{clip.num_frames - 1}")
    sequence, subject, label = clip_ids(path)
    motion = to_motion(clip, sequence, subject, "show", label).select(np.array(frames))
    body = load_body_model(args.body)
    rng = np.random.default_rng(0)
    batch = body.pose(motion.poses, motion.trans, np.stack([body.subject_shape(rng)] * len(frames)))
    vertices, keypoints = place_on_floor(batch.vertices, batch.keypoints)   # as in the datasets
    print(render_retarget(source_joint_positions(clip)[frames], vertices, keypoints, frames, path.name, Path(args.out)))
    return 0
