"""``python cli.py evaluate``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

from baselines.registry import BUILTIN
from commands.options import frame_options, method_names, method_options, parse_params, parse_sizes
from core.errors import UserError
from generators.sensors.profiles import PROFILES

NAME = "evaluate"
HELP = "evaluate methods: accuracy, safety, timing -> result records"
ON_INTERRUPT = "the records of the methods that finished are kept"


def add_arguments(parser) -> None:
    parser.add_argument("--method", required=True,
                        help=f"a method name ({', '.join(BUILTIN)} or a plugin's), a comma list, 'all', 'sensor' (every "
                             "sensor-track method), or module:Class")
    parser.add_argument("--data", required=True, help="dataset directory DIR/<dataset>/<version>")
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
    parser.add_argument("--out", required=True, help="RESULT.json for one method; a directory for several")
    method_options(parser)


def run(args) -> int:
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from benchmark.records import write_result
    from benchmark.report import accuracy_table, timing_table
    from dataset.frames import load_eval_set

    names = method_names(args.method)
    params = parse_params(args.param or [], names)
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise UserError("--device cuda: no CUDA GPU is visible to torch (torch.cuda.is_available() is False); "
                            "use --device cpu")
    out = Path(args.out)
    several = len(names) > 1
    if not several:  # one method: a bad name or parameter is the user's error, found before any data is read
        from baselines.registry import make_method

        make_method(names[0], params.get(names[0]), args.device)
    if several and (out.suffix == ".json" or (out.exists() and not out.is_dir())):
        raise UserError(f"--out {out}: with several methods --out is a directory (DIR/<method>.json is written)")
    if not several and out.is_dir():
        raise UserError(f"--out {out} is a directory: with one method --out is the record's file, e.g. {out}/NAME.json")
    sizes = parse_sizes(args.sizes)
    config = EvalConfig(seed=args.seed, device=args.device, sizes=sizes, warmup=args.warmup, runs=args.runs,
                        budget_s=args.time_budget or None, timing=not args.no_timing and bool(sizes))
    data = load_eval_set(Path(args.data), split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))

    def path_of(name: str) -> Path:
        return out / f"{name.replace(':', '_').replace('/', '_')}.json" if several else out

    def save(result) -> None:  # as each method finishes, so an interrupted run keeps what is done
        write_result(path_of(result.name), result.record, result.predictions, data)

    results = evaluate_methods(names, data, config, params, log=log, on_result=save)
    for r in results:
        if r.record["speedup"]:
            save(r)  # now with the speed-up over trimesh-gt measured in this run
        if log:
            log(f"wrote {path_of(r.name)}")
    records = [r.record for r in results]
    print(f"{data.dataset['name']} {data.dataset['version']} {data.dataset['split']}, observed by "
          f"{data.dataset['observation']}: {len(data.sample_ids)} frames x {data.sdf.shape[1]} queries, seed {args.seed}")
    print(accuracy_table(records))
    if config.timing:
        print()
        print(timing_table(records))
    return 0 if all(r.ok for r in results) else 1
