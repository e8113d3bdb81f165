"""``python cli.py leaderboard``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "leaderboard"
HELP = "verify every record and render LEADERBOARD.md and an offline HTML page"


def add_arguments(parser) -> None:
    parser.add_argument("--results", default="leaderboard/results", help="folder of result records (searched recursively)")
    parser.add_argument("--data", nargs="+", default=[], help="dataset directories the records were measured on")
    parser.add_argument("--out", default="leaderboard/site", help="folder for index.html and its plots")
    parser.add_argument("--markdown", help="where LEADERBOARD.md goes (default OUT/LEADERBOARD.md)")


def run(args) -> int:
    from leaderboard.build import build_leaderboard

    built = build_leaderboard(Path(args.results), [Path(d) for d in args.data], Path(args.out),
                              Path(args.markdown) if args.markdown else None,
                              log=lambda msg: print(msg, file=sys.stderr))
    print(f"{len(built.rendered)} records rendered, {len(built.skipped)} skipped", file=sys.stderr)
    print(built.markdown)
    print(built.page)
    return 1 if built.skipped else 0
