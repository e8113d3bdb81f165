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
    parser.add_argument("--allow-unisolated", action="store_true",
                        help="render records whose method ran in the harness's process (isolation none; every record "
                             "from before the isolated runner), marked so in the 'checked' column")
    parser.add_argument("--rerun", action="store_true",
                        help="run each record's method again, isolated, on a sample of its frames and time it next to "
                             "trimesh-gt here; rows not reproduced are skipped, reproduced ones marked re-run")


def run(args) -> int:
    from leaderboard.build import build_leaderboard

    built = build_leaderboard(Path(args.results), [Path(d) for d in args.data], Path(args.out),
                              Path(args.markdown) if args.markdown else None,
                              log=lambda msg: print(msg, file=sys.stderr), allow_unisolated=args.allow_unisolated,
                              rerun=args.rerun)
    print(f"{len(built.rendered)} records rendered, {len(built.skipped)} skipped", file=sys.stderr)
    print(built.markdown)
    print(built.page)
    return 1 if built.skipped else 0
