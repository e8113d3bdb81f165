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


def run(args) -> int:
    from benchmark.offline import write_queries
    from core.errors import UserError
    from dataset.frames import load_eval_set

    out = Path(args.out)
    if out.suffix != ".npz":
        raise UserError(f"--out {out}: the queries file is an .npz")
    data = load_eval_set(Path(args.data), split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    write_queries(out, data, args.seed)
    print(f"{out}: {len(data.sample_ids)} frames x {data.query_points.shape[1]} queries of {data.dataset['name']} "
          f"{data.dataset['version']} {data.dataset['split']}, observed by {data.dataset['observation']}; score "
          f"predictions (frames, queries) with: python cli.py evaluate --predictions PRED.npy --queries-file {out} "
          f"--method NAME --data {args.data} --out RESULT.json")
    return 0
