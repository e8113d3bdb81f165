"""``python cli.py gradients``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

from commands.options import frame_options, method_names, method_options, parse_params
from generators.sensors.profiles import PROFILES

NAME = "gradients"
HELP = "gradient accuracy (angle to the exact gradient) and cost, per method"


def add_arguments(parser) -> None:
    parser.add_argument("--method", required=True, help="a method name, a comma list, 'all', or 'sensor'")
    parser.add_argument("--data", required=True, help="dataset directory DIR/<dataset>/<version>")
    parser.add_argument("--split", default="test", help="a split that stores meshes (default test)")
    parser.add_argument("--observation", default="ideal", help=f"observation profile, one of: {', '.join(PROFILES)}")
    frame_options(parser, 30, "frames chosen by seed")
    parser.add_argument("--runs", type=int, default=30, help="timed calls of query and of gradient (default 30)")
    parser.add_argument("--out", required=True, help="RESULT.json (schemas/gradient_result.schema.json)")
    method_options(parser)


def run(args) -> int:
    from benchmark.gradients import GradientConfig, gradient_table, run_gradients, write_gradients
    from dataset.frames import load_eval_set

    names = method_names(args.method, args.observation)
    params = parse_params(args.param or [], names)
    data = load_eval_set(Path(args.data), split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    record = run_gradients(names, data, GradientConfig(seed=args.seed, runs=args.runs), params, log)
    write_gradients(Path(args.out), record)
    print(gradient_table(record))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0 if all(e["status"] == "ok" for e in record["methods"].values()) else 1
