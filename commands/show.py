"""``python cli.py show``: its arguments and its handler."""

from __future__ import annotations

import argparse
from pathlib import Path

from commands.options import dataset_arg, parse_params
from core.errors import UserError

NAME = "show"
HELP = ("draw samples: the shaded body from the front and the side beside SDF slices "
        "through the pelvis; with --method, its prediction and error slices")


def add_arguments(parser) -> None:
    parser.add_argument("path", nargs="?", help=argparse.SUPPRESS)
    parser.add_argument("--data", help="dataset directory DIR/<dataset>/<version> (a bare DIR also works, for one release)")
    parser.add_argument("--sample", action="append", help="sample id (repeatable; default: 3 test samples)")
    parser.add_argument("--observation", help="the profile whose estimated keypoints and observed points are overlaid, and "
                                              "which a --method sees (default tof-2, or the first stored)")
    parser.add_argument("--method", help="a registered method: draw its prediction and error beside the ground truth")
    parser.add_argument("--param", action="append", metavar="KEY=VALUE", help="method parameter (repeatable)")
    parser.add_argument("--spacing", type=float, default=0.0025, help="slice grid spacing in metres (default 0.0025)")
    parser.add_argument("--out", required=True, help="PNG file to write")


def run(args) -> int:
    from dataset.reader import open_dataset
    from pictures.samples import default_samples, render_samples

    method = None
    if args.method:
        from baselines.registry import make_method

        method = make_method(args.method, parse_params(args.param or [], [args.method]).get(args.method))
    if not 0.0005 <= args.spacing <= 0.05:
        raise UserError(f"--spacing {args.spacing}: give the slice grid spacing in metres, 0.0005 to 0.05")
    dataset = open_dataset(dataset_arg(args), validate=False)
    ids = args.sample or default_samples(dataset)
    print(render_samples(dataset, ids, Path(args.out), args.observation, method, args.method, args.spacing))
    return 0
