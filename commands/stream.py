"""``python cli.py stream``: the streaming track (``docs/streaming.md``): its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

from commands.options import isolation_from, isolation_options, method_names, method_options, parse_params
from core.errors import UserError
from core.files import file_name
from generators.sensors.profiles import PROFILES

NAME = "stream"
HELP = "the streaming track: replay contiguous takes through methods -> stream records (lag, ghosts, jitter)"
ON_INTERRUPT = "the records of the methods that finished are kept"


def add_arguments(parser) -> None:
    parser.add_argument("--data", help="a contiguous dataset DIR/<dataset>/<version> (generate --stream-frames N)")
    parser.add_argument("--method", default="sensor",
                        help="method names, a comma list, or 'sensor' (every sensor-track method; the default)")
    parser.add_argument("--observation", default="ideal,tof-1,tof-2",
                        help=f"observation profiles, comma-separated, of: {', '.join(PROFILES)} (default ideal,tof-1,tof-2)")
    parser.add_argument("--split", default="test", help="the split scored (default test)")
    parser.add_argument("--calibration-split", default="val", help="the split the margins are fitted on (default val)")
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
    from benchmark.records import write_checked
    from benchmark.stream_truth import motion_truth
    from benchmark.streaming import StreamConfig, paired_block, stream_method
    from dataset.streams import load_stream
    if not args.data:
        raise UserError("give the contiguous dataset with --data DIR/<dataset>/<version>")
    names = method_names(args.method)
    params = parse_params(args.param or [], names)
    for name in names:                     # an unknown name is the user's error, found before any data is read
        find_method(name)
    profiles = [p for p in args.observation.split(",") if p]
    unknown = [p for p in profiles if p not in PROFILES]
    if unknown or not profiles:
        raise UserError(f"--observation {args.observation!r}: choose profiles from {', '.join(PROFILES)}")
    log = (lambda _: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    isolation = isolation_from(args, hidden=(Path(args.data).resolve().parent, out.resolve()), log_dir=out)
    config = StreamConfig(args.seed, args.device, isolation)
    truth = {}
    for profile in profiles:
        test = load_stream(Path(args.data), args.split, profile, args.queries, args.seed)
        val = load_stream(Path(args.data), args.calibration_split, profile, args.queries, args.seed)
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
                record["against_parent"] = paired_block(answers[name], answers[parent], parent, test, truth["test"],
                                                        args.seed)
            if record["status"] != "ok":
                log(f"{name}: FAILED: {record['error']}")
            write_checked(out / profile / file_name(name), record, "stream_result")
