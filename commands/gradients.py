"""``python cli.py gradients``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

from commands.options import (build_each, draw_options, frame_options, hidden_folders, isolation_from,
                              isolation_options, method_names, method_options, parse_params, require_test_split,
                              scoring_draw)
from core.errors import UserError
from generators.sensors.profiles import PROFILES

NAME = "gradients"
HELP = "gradient accuracy (angle to the exact gradient) and cost, per method"


def add_arguments(parser) -> None:
    parser.add_argument("--method", required=True, help="a method name, a comma list, 'all', or 'sensor'")
    draw_options(parser, 8, "default: the default config of 'generate --dataset synthetic'")
    parser.add_argument("--split", default="test", help="with --public-split: a split that stores meshes (default test)")
    parser.add_argument("--observation", default="ideal", help=f"observation profile, one of: {', '.join(PROFILES)}")
    frame_options(parser, 30, "frames chosen by seed")
    parser.add_argument("--runs", type=int, default=30, help="timed calls of query and of gradient (default 30)")
    parser.add_argument("--out", required=True, help="RESULT.json (schemas/gradient_result.schema.json)")
    isolation_options(parser)
    method_options(parser)


def run(args) -> int:
    from benchmark.gradients import GradientConfig, gradient_table, run_gradients, write_gradients
    from benchmark.harness.timing import MIN_RUNS
    from dataset.frames import load_eval_set

    names = method_names(args.method, args.observation)
    params = parse_params(args.param or [], names)
    require_test_split(args)
    config = GradientConfig(seed=args.seed, runs=args.runs)
    if args.frames < config.warmup + MIN_RUNS:
        raise UserError(f"timing shows each frame once: it needs at least {config.warmup} warm-up + {MIN_RUNS} timed "
                        f"frames, --frames {config.warmup + MIN_RUNS}; got {args.frames}")
    isolation = isolation_from(args, hidden=hidden_folders(args, Path(args.out).parent), log_dir=None)
    build_each(names, params, "cpu", isolation)
    draw = scoring_draw(args)
    data = load_eval_set(draw.path, split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    record = run_gradients(names, data, config, params, log, isolation)
    write_gradients(Path(args.out), {**record, "draw": draw.sealed()})   # written once scoring has finished
    print(gradient_table(record))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0 if all(e["status"] == "ok" for e in record["methods"].values()) else 1
