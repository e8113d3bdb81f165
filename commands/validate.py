"""``python cli.py validate``: its arguments and its handler."""

from __future__ import annotations

import argparse
import sys

from commands.options import dataset_arg

NAME = "validate"
HELP = "check schema, hashes, leakage, shapes, dtypes, NaNs (exit 1 on problems)"


def add_arguments(parser) -> None:
    parser.add_argument("path", nargs="?", help=argparse.SUPPRESS)
    parser.add_argument("--data", help="dataset directory DIR/<dataset>/<version> (a bare DIR also works, for one release)")


def run(args) -> int:
    from dataset.validate import dataset_leakage, validate_dataset

    root = dataset_arg(args)
    problems = validate_dataset(root)
    for p in problems:
        print(p)
    if not problems:
        print(dataset_leakage(root).summary(), file=sys.stderr)
    print(f"{root}: {'valid' if not problems else f'{len(problems)} problem(s)'}", file=sys.stderr)
    return 1 if problems else 0
