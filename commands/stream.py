"""``python cli.py stream``: the streaming track (``docs/streaming.md``): its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

from commands.options import (build_each, draw_options, hidden_folders, isolation_from, isolation_options, method_names,
                              method_options, parse_params, scoring_draw)
from core.errors import UserError
from core.files import file_name
from generators.sensors.profiles import PROFILES

NAME = "stream"
HELP = "the streaming track: replay contiguous takes through methods -> stream records (lag, ghosts, jitter)"
ON_INTERRUPT = "the records of the methods that finished are kept"
STREAM_DEFAULT = {"stream_frames": 45, "variants": 1, "queries": 2048}   # docs/streaming.md's set, drawn anew


def add_arguments(parser) -> None:
    draw_options(parser, 24, "a contiguous set: generate --stream-frames N; default: 1.5 s procedural takes, "
                             f"{STREAM_DEFAULT['stream_frames']} frames each, a procedural draw's sequences shared "
                             "between val and test")
    parser.add_argument("--method", default="sensor",
                        help="method names, a comma list, or 'sensor' (every sensor-track method; the default)")
    parser.add_argument("--observation", default="ideal,tof-1,tof-2",
                        help=f"observation profiles, comma-separated, of: {', '.join(PROFILES)} (default ideal,tof-1,tof-2)")
    parser.add_argument("--split", default="test", help="with --public-split: the split scored (default test)")
    parser.add_argument("--calibration-split", default="val",
                        help="with --public-split: the split the margins are fitted on (default val)")
    parser.add_argument("--queries", type=int, default=1000, help="queries per frame, subsampled per stratum (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="chooses the queries and the intervals' draws (default 0)")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--out", default="leaderboard/streaming", help="records go to OUT/<observation>/<method>.json")
    parser.add_argument("--markdown", help="render the tables of every record under --out into this file, after the run "
                                           "(and the margin-latency pictures beside it)")
    parser.add_argument("--render-only", action="store_true", help="run nothing: only render --markdown from --out")
    isolation_options(parser)
    method_options(parser)


def run(args) -> int:
    from leaderboard.streaming import read_stream_records, streaming_markdown, write_pictures

    out = Path(args.out)
    if args.render_only and not args.markdown:
        raise UserError("--render-only renders the table: give --markdown FILE")
    if not args.render_only:
        _run(args, out)
    if args.markdown:
        from core.files import atomic_write

        records = read_stream_records(out)
        write_pictures(records, Path(args.markdown).parent)
        atomic_write(Path(args.markdown), streaming_markdown(records).encode())
        print(f"wrote {args.markdown}", file=sys.stderr)
    return 0


def _run(args, out: Path) -> None:
    from baselines.registry import find_method
    from benchmark.stream_record import answer_arrays, write_stream
    from benchmark.stream_truth import motion_truth
    from benchmark.streaming import StreamConfig, paired_block, stream_method
    from dataset.streams import load_stream, require_contiguous
    names = method_names(args.method)
    params = parse_params(args.param or [], names)
    for name in names:                     # an unknown name is the user's error, found before any data is read
        find_method(name)
    profiles = [p for p in args.observation.split(",") if p]
    unknown = [p for p in profiles if p not in PROFILES]
    if unknown or not profiles:
        raise UserError(f"--observation {args.observation!r}: choose profiles from {', '.join(PROFILES)}")
    if (args.split, args.calibration_split) != ("test", "val") and not args.public_split:
        raise UserError("--split and --calibration-split choose a public set's splits: add --public-split (never "
                        "ranked); a withheld draw is scored on its test split, its margins fitted on its val split")
    if args.data:
        require_contiguous(Path(args.data))   # before any draw is made beside it
    log = (lambda _: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    isolation = isolation_from(args, hidden=hidden_folders(args, out), log_dir=out)
    build_each(names, params, args.device, isolation)
    draw = scoring_draw(args, ("val", "test"), **STREAM_DEFAULT)
    config = StreamConfig(args.seed, args.device, isolation)
    truth, written, paths = {}, [], []
    for profile in profiles:
        test = load_stream(draw.path, args.split, profile, args.queries, args.seed)
        val = load_stream(draw.path, args.calibration_split, profile, args.queries, args.seed)
        if not truth:                      # the frames and queries are those of every profile
            log(f"motion truth: {len(test.takes)} test and {len(val.takes)} {args.calibration_split} takes")
            truth = {"test": motion_truth(test, args.seed), "val": motion_truth(val, args.seed)}
        answers = {}
        for name in names:
            log(f"{profile}: {name}: {len(test.takes)} takes, {len(test.data.sample_ids)} frames "
                f"(+ {len(val.data.sample_ids)} {args.calibration_split} frames)")
            record, answers[name] = stream_method(name, params.get(name), test, val, truth["test"], truth["val"], config)
            parent = find_method(name).parent
            if record["status"] == "ok" and answers.get(parent) is not None:
                record["against_parent"] = paired_block(answers[name][0], answers[parent][0], parent, test,
                                                        truth["test"], args.seed)
            if record["status"] != "ok":
                log(f"{name}: FAILED: {record['error']}")
            arrays = answer_arrays(test, val, *answers[name]) if answers[name] else None
            written.append(write_stream(out / profile / file_name(name), {**record, "draw": draw.block}, arrays))
            paths.append(out / profile / file_name(name))
    for path, record in zip(paths, written):       # scoring has finished: the seed is revealed
        write_stream(path, {**record, "draw": draw.sealed()})
    if draw.seed is not None:
        log(f"withheld draw: seed {draw.seed}, kept in {draw.path}")
