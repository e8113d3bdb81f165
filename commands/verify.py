"""``python cli.py verify``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "verify"
HELP = "recompute a result record's metrics from its predictions and dataset (exit 1 on a difference)"


def add_arguments(parser) -> None:
    parser.add_argument("records", nargs="+", help="result record JSON files")
    parser.add_argument("--data", required=True, help="the dataset directory DIR/<dataset>/<version> they were measured on")


def run(args) -> int:
    from leaderboard.verify import verify_record

    failed = 0
    for path in args.records:
        checked = verify_record(Path(path), Path(args.data))
        if checked.ok:
            print(f"{path}: verified (every metric recomputed from its predictions and {args.data})")
        else:
            failed += 1
            print(f"{path}: does not verify", file=sys.stderr)
            for problem in checked.problems:
                print(f"  {problem}", file=sys.stderr)
    return 1 if failed else 0
