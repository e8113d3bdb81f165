"""``python cli.py export-queries``: its arguments and its handler."""

from __future__ import annotations

from pathlib import Path

from commands.options import frame_options
from generators.sensors.profiles import PROFILES

NAME = "export-queries"
HELP = "write an evaluation's inputs (observations and query points, no ground truth) for a method outside Python"


def add_arguments(parser) -> None:
    parser.add_argument("--data", required=True, help="dataset directory DIR/<dataset>/<version>")
    parser.add_argument("--split", default="test", help="split (default test)")
    parser.add_argument("--observation", default="ideal", help=f"observation profile, one of: {', '.join(PROFILES)}")
    frame_options(parser, 100, "frames (samples) chosen by seed")
    parser.add_argument("--out", required=True, help="the queries file to write (.npz; benchmark/offline.py lists "
                                                     "its arrays)")
    parser.add_argument("--bag", help="also write the frames as a ROS 2 bag in this new directory (benchmark/ros_bag.py "
                                      "lists its topics; needs rosbags)")
    parser.add_argument("--fps", type=float, default=30.0,
                        help="with --bag: the sequences' frame rate, for the stamps (default 30, the procedural clips')")


def run(args) -> int:
    from benchmark.offline import queries_arrays, write_queries
    from core.errors import UserError
    from dataset.frames import load_eval_set
    from dataset.reader import read_manifest

    out = Path(args.out)
    if out.suffix != ".npz":
        raise UserError(f"--out {out}: the queries file is an .npz")
    data = load_eval_set(Path(args.data), split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    arrays = queries_arrays(data, args.seed)
    if args.bag:                                  # first: a bag that cannot be written stops before any file
        from benchmark.ros_bag import TOPICS, frame_times, write_bag

        rows = read_manifest(Path(args.data), ["sample_id", "sequence_id", "shape_variant", "frame_index"])
        take = {s: i for i, s in enumerate(rows["sample_id"])}
        at = [take[s] for s in data.sample_ids]
        people = [f"{rows['sequence_id'][i]} v{rows['shape_variant'][i]}" for i in at]    # one body, one take
        write_bag(Path(args.bag), arrays, frame_times(people, [int(rows["frame_index"][i]) for i in at], args.fps))
        print(f"{args.bag}: the same frames as a ROS 2 bag (topics {', '.join(TOPICS)})")
    write_queries(out, arrays)
    print(f"{out}: {len(data.sample_ids)} frames x {data.query_points.shape[1]} queries of {data.dataset['name']} "
          f"{data.dataset['version']} {data.dataset['split']}, observed by {data.dataset['observation']}; score "
          f"predictions (frames, queries) with: python cli.py evaluate --predictions PRED.npy --queries-file {out} "
          f"--method NAME --data {args.data} --out RESULT.json")
    return 0
