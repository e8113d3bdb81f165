"""``python cli.py calibrate``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

from commands.options import (build_each, draw_options, frame_options, hidden_folders, isolation_from,
                              isolation_options, method_names, method_options, parse_params, scoring_draw)
from core.errors import UserError
from core.files import file_name
from generators.sensors.profiles import PROFILES

NAME = "calibrate"
HELP = "safety margins by split-conformal calibration on val, checked on test (of a withheld draw)"
ON_INTERRUPT = "the records of the methods that finished are kept"


def add_arguments(parser) -> None:
    parser.add_argument("--method", required=True, help="a method name, a comma list, 'all', or 'sensor' (every "
                                                        "sensor-track method)")
    draw_options(parser, 16, "its val and test splits with --public-split; default: the default config of "
                             "'generate --dataset synthetic'; a procedural draw's sequences are shared between val and "
                             "test")
    parser.add_argument("--observation", default="ideal", help=f"observation profile, one of: {', '.join(PROFILES)}")
    parser.add_argument("--alpha", type=float, default=0.01,
                        help="the violation rate printed (default 0.01; the record always holds 0.01 and 0.001 too)")
    parser.add_argument("--calibration-frames", type=int, default=200, help="val frames chosen by seed (default 200)")
    frame_options(parser, 100, "test frames chosen by seed, as evaluate")
    parser.add_argument("--out", required=True, help="F.json for one method, or a directory (DIR/<method>.json)")
    isolation_options(parser)
    method_options(parser)


def run(args) -> int:
    from benchmark.calibration_record import CalibrationProtocol, load_splits, run_calibration, write_calibration
    from benchmark.harness.records import write_checked
    from benchmark.report import calibration_table

    names = method_names(args.method, args.observation)
    params = parse_params(args.param or [], names)
    if not 0 < args.alpha < 1:
        raise UserError(f"--alpha {args.alpha}: give a rate between 0 and 1, e.g. 0.01")
    out = Path(args.out)
    if len(names) > 1 and out.suffix == ".json":
        raise UserError(f"--out {out}: with several methods --out is a directory (DIR/<method>.json is written)")
    folder = out.parent if out.suffix == ".json" else out
    isolation = isolation_from(args, hidden=hidden_folders(args, folder), log_dir=None)
    build_each(names, params, "cpu", isolation)
    protocol = CalibrationProtocol(args.calibration_frames, args.frames, args.queries, args.seed,
                                   tuple(sorted({args.alpha, 0.01, 0.001}, reverse=True)))
    draw = scoring_draw(args, ("val", "test"))
    val, test = load_splits(draw.path, args.observation, protocol)
    written = []
    for name in names:
        if not args.quiet:
            print(f"{name}: {len(val.sample_ids)} val + {len(test.sample_ids)} test frames x {protocol.queries} "
                  f"queries, observed by {args.observation}", file=sys.stderr)
        record, predictions = run_calibration(name, val, test, protocol, params.get(name), progress=not args.quiet,
                                              isolation=isolation)
        path = out if out.suffix == ".json" else out / file_name(name)
        written.append((path, write_calibration(path, {**record, "draw": draw.block}, predictions, val, test)))
    records = [write_checked(path, {**record, "draw": draw.sealed()}, "calibration_result")
               for path, record in written]   # scoring has finished: the seed is revealed (the predictions stay)
    for path, _ in written:
        if not args.quiet:
            print(f"wrote {path}", file=sys.stderr)
    if draw.seed is not None:
        print(f"withheld draw: seed {draw.seed}, kept in {draw.path} (python cli.py verify regenerates it from a record)")
    print(calibration_table(records, args.alpha))
    return 0
