"""``python cli.py verify``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "verify"
HELP = "recompute a result record's metrics from its predictions and dataset (exit 1 on a difference)"


def add_arguments(parser) -> None:
    parser.add_argument("records", nargs="+", help="result record JSON files")
    parser.add_argument("--data", required=True, help="the dataset directory DIR/<dataset>/<version> they were measured on")
    parser.add_argument("--rerun", action="store_true",
                        help="also run each record's method again (in its own sandboxed process) on a sample of its "
                             "frames, timed next to trimesh-gt here, and flag predictions or speed-ups not reproduced")


def run(args) -> int:
    from leaderboard.rerun import rerun_record
    from leaderboard.verify import verify_record

    failed = 0
    for path in args.records:
        checked = verify_record(Path(path), Path(args.data))
        if checked.ok and args.rerun:
            again = rerun_record(Path(path), checked.record, Path(args.data))
            checked.problems.extend(again.problems)
            if again.ok:
                speed = again.speedup or {}
                print(f"{path}: re-run on {len(again.frames)} frames: predictions within "
                      f"{again.max_prediction_difference_m:.2g} m" + (
                          f", speed-up {speed['measured']:.1f}x (record {speed['claimed']:.1f}x)"
                          if speed.get("measured") else ""))
        if checked.ok:
            print(f"{path}: verified (every metric recomputed from its predictions and {args.data})")
        else:
            failed += 1
            print(f"{path}: does not verify", file=sys.stderr)
            for problem in checked.problems:
                print(f"  {problem}", file=sys.stderr)
    return 1 if failed else 0
