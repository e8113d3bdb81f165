"""``python cli.py evaluate``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

from baselines.registry import BUILTIN
from commands.options import (build_each, draw_options, frame_options, hidden_folders, isolation_from,
                              isolation_options, method_names, method_options, parse_params, parse_sizes,
                              require_test_split, scoring_draw)
from core.errors import UserError
from generators.sensors.profiles import PROFILES

NAME = "evaluate"
HELP = "evaluate methods: accuracy, safety, timing -> result records"
ON_INTERRUPT = "the records of the methods that finished are kept"


def add_arguments(parser) -> None:
    parser.add_argument("--method", required=True,
                        help=f"a method name ({', '.join(BUILTIN)} or a plugin's), a comma list, 'all', 'sensor' (every "
                             "sensor-track method), or module:Class")
    draw_options(parser, 8, "default: the default config of 'generate --dataset synthetic'")
    parser.add_argument("--split", default="test", help="split to evaluate on (default test)")
    parser.add_argument("--observation", default="ideal",
                        help=f"observation profile the methods see, one of: {', '.join(PROFILES)} (default ideal; "
                             "docs/SENSORS.md)")
    frame_options(parser, 100, "frames (samples) chosen by seed")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"),
                        help="where methods that can run on a GPU run (default cpu)")
    parser.add_argument("--sizes", default="1000,5000,20000,50000", help="query counts timed (default 1000,5000,20000,50000)")
    parser.add_argument("--warmup", type=int, default=10, help="warm-up calls per measurement (default 10)")
    parser.add_argument("--runs", type=int, default=100, help="timed calls per measurement (default 100)")
    parser.add_argument("--time-budget", type=float, default=10.0,
                        help="seconds per measurement before runs are cut (default 10; 0 = no limit)")
    parser.add_argument("--no-timing", action="store_true", help="accuracy only")
    parser.add_argument("--jobs", type=int, default=1,
                        help="methods evaluated at once, each in its own process (with --no-timing only; default 1)")
    parser.add_argument("--out", default="results",
                        help="a directory (DIR/<method>.json), or RESULT.json for one method (default results)")
    parser.add_argument("--predictions",
                        help="score SDF values computed outside the suite: a .npy (frames, queries) in the order of "
                             "--queries-file (python cli.py export-queries writes it); --method names the method; "
                             "the record is marked offline: untimed, self-reported")
    parser.add_argument("--queries-file", help="with --predictions: the queries file the values answer")
    parser.add_argument("--inputs", default="keypoints,surface_points,cameras",
                        help="with --predictions: what the method used of the queries file (default "
                             "keypoints,surface_points,cameras)")
    isolation_options(parser)
    method_options(parser)


def run(args) -> int:
    if args.predictions or args.queries_file:
        return _offline(args)
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from benchmark.harness.records import write_result
    from benchmark.harness.timing import MIN_RUNS
    from benchmark.report import accuracy_table, timing_table
    from core.files import file_name
    from dataset.frames import load_eval_set
    from dataset.reader import Dataset
    from pictures.method_slices import slice_probe

    names = method_names(args.method, args.observation)
    params = parse_params(args.param or [], names)
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise UserError("--device cuda: no CUDA GPU is visible to torch (torch.cuda.is_available() is False); "
                            "use --device cpu")
    out = Path(args.out)
    several = len(names) > 1 or out.suffix != ".json"
    if (len(names) > 1 and out.suffix == ".json") or (out.exists() and not out.is_dir() and out.suffix != ".json"):
        raise UserError(f"--out {out}: with several methods --out is a directory (DIR/<method>.json is written); "
                        "RESULT.json names one method's record")
    if out.suffix == ".json" and out.is_dir():
        raise UserError(f"--out {out} is a directory: give a record's file (NAME.json) or a folder without .json")
    sizes = parse_sizes(args.sizes)
    results_dir = out if several else out.parent
    results_dir.mkdir(parents=True, exist_ok=True)
    require_test_split(args)
    timing = not args.no_timing and bool(sizes)
    if timing and args.frames < args.warmup + MIN_RUNS:
        raise UserError(f"timing shows each frame once: it needs at least --warmup + {MIN_RUNS} = "
                        f"{args.warmup + MIN_RUNS} --frames, got {args.frames} (or --no-timing)")
    isolation = isolation_from(args, hidden=hidden_folders(args, results_dir), log_dir=results_dir)
    build_each(names, params, args.device, isolation)
    config = EvalConfig(seed=args.seed, device=args.device, sizes=sizes, warmup=args.warmup, runs=args.runs,
                        budget_s=args.time_budget or None, timing=timing, isolation=isolation, jobs=args.jobs)
    draw = scoring_draw(args)
    data_root = draw.path
    data = load_eval_set(data_root, split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    probe = slice_probe(Dataset(data_root), args.observation)

    def path_of(name: str) -> Path:
        return out / file_name(name) if several else out

    def save(result, block: dict) -> None:  # as each method finishes, so an interrupted run keeps what is done
        result.record["draw"] = block
        write_result(path_of(result.name), result.record, result.predictions, data, result.probe)

    results = evaluate_methods(names, data, config, params, log=log, on_result=lambda r: save(r, draw.block),
                               probe=probe)
    for r in results:
        save(r, draw.sealed())  # scoring has finished: the seed is revealed, and the speed-up over trimesh-gt is in
        if log:
            log(f"wrote {path_of(r.name)}")
    records = [r.record for r in results]
    if draw.seed is not None:
        print(f"withheld draw: seed {draw.seed}, kept in {data_root} (python cli.py verify regenerates it from a record)")
    else:
        print("public split: these records are marked so and never ranked")
    print(f"{data.dataset['name']} {data.dataset['version']} {data.dataset['split']}, observed by "
          f"{data.dataset['observation']}: {len(data.sample_ids)} frames x {data.sdf.shape[1]} queries, seed {args.seed}")
    print(accuracy_table(records))
    if config.timing:
        print()
        print(timing_table(records))
    return 0 if all(r.ok for r in results) else 1


def _offline(args) -> int:
    """``--predictions``: score values computed elsewhere on the frames of ``--queries-file``."""
    from benchmark.evaluate import EvalConfig
    from benchmark.harness.records import new_record, write_result
    from benchmark.offline import offline_block, read_offline_predictions, read_queries_meta
    from benchmark.report import accuracy_table
    from core.files import file_sha256
    from core.metrics import evaluate_predictions
    from core.types import INPUTS
    from dataset.frames import load_eval_set
    from dataset.reader import read_card

    if not (args.predictions and args.queries_file):
        raise UserError("--predictions and --queries-file go together: the values and the queries file they answer")
    if "," in args.method or args.method in BUILTIN or args.method in ("all", "sensor"):
        raise UserError(f"--method {args.method}: with --predictions it names your one method, not a registered one")
    inputs = [i for i in args.inputs.split(",") if i]
    if not inputs or set(inputs) - set(INPUTS):
        raise UserError(f"--inputs {args.inputs}: a comma list of {', '.join(sorted(INPUTS))}")
    meta = read_queries_meta(Path(args.queries_file))
    card = read_card(Path(args.data))
    if card["content_hash"] != meta["dataset"]["content_hash"]:
        raise UserError(f"--queries-file {args.queries_file} comes from {meta['dataset']['name']} "
                        f"{meta['dataset']['version']} ({meta['dataset']['content_hash'][:12]}), --data {args.data} is "
                        f"{card['name']} {card['version']} ({card['content_hash'][:12]})")
    data = load_eval_set(Path(args.data), split=meta["dataset"]["split"], frames=meta["frames"],
                         queries=meta["queries_per_frame"], seed=meta["seed"], observation=meta["dataset"]["observation"])
    pred, digest = read_offline_predictions(Path(args.predictions), data.sdf.shape)
    record = new_record(args.method, data, EvalConfig(seed=meta["seed"], timing=False).protocol())
    record["method"], record["offline"] = offline_block(args.method, inputs, digest, file_sha256(Path(args.queries_file)))
    record["metrics"] = evaluate_predictions(pred, data.sdf, data.stratum, data.groups(), meta["seed"], data.seen)
    record["status"] = "ok"
    out = Path(args.out)
    write_result(out, record, pred, data)
    print(f"{out}: offline (untimed, self-reported) record of {args.method} on {data.dataset['name']} "
          f"{data.dataset['version']} {data.dataset['split']}, observed by {data.dataset['observation']}")
    print(accuracy_table([record]))
    return 0
