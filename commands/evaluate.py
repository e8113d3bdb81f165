"""``python cli.py evaluate``: its arguments and its handler."""

from __future__ import annotations

import sys
from pathlib import Path

from baselines.registry import BUILTIN
from commands.options import (frame_options, isolation_from, isolation_options, method_names, method_options,
                              parse_params, parse_sizes)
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
    parser.add_argument("--jobs", type=int, default=1,
                        help="methods evaluated at once, each in its own process (with --no-timing only; default 1)")
    parser.add_argument("--out", required=True, help="RESULT.json for one method; a directory for several")
    parser.add_argument("--fresh-seed", action="store_true",
                        help="score on a test split generated now, from --data's config and a seed drawn now (new "
                             "procedural subjects and motions; the records name the seed): the generalisation gap")
    parser.add_argument("--fresh-sequences", type=int, default=8, help="sequences of the fresh draw (default 8)")
    parser.add_argument("--fresh-dir", default="data/fresh",
                        help="where the fresh draw's dataset is kept, as FRESH_DIR/seed-S/ (default data/fresh)")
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
    from benchmark.records import write_result
    from benchmark.report import accuracy_table, timing_table
    from benchmark.runner import close_method, open_method
    from dataset.frames import load_eval_set
    from dataset.reader import Dataset
    from pictures.method_slices import slice_probe

    names = method_names(args.method)
    params = parse_params(args.param or [], names)
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise UserError("--device cuda: no CUDA GPU is visible to torch (torch.cuda.is_available() is False); "
                            "use --device cpu")
    out = Path(args.out)
    several = len(names) > 1
    if several and (out.suffix == ".json" or (out.exists() and not out.is_dir())):
        raise UserError(f"--out {out}: with several methods --out is a directory (DIR/<method>.json is written)")
    if not several and out.is_dir():
        raise UserError(f"--out {out} is a directory: with one method --out is the record's file, e.g. {out}/NAME.json")
    sizes = parse_sizes(args.sizes)
    results_dir = out if several else out.parent
    results_dir.mkdir(parents=True, exist_ok=True)
    hidden = (Path(args.data).resolve().parent, results_dir.resolve())
    if args.fresh_seed:
        Path(args.fresh_dir).mkdir(parents=True, exist_ok=True)
        hidden += (Path(args.fresh_dir).resolve(),)
    isolation = isolation_from(args, hidden=hidden, log_dir=results_dir)
    if not several:  # one method: a bad name or parameter is the user's error, found before any data is read
        close_method(open_method(names[0], params.get(names[0]), args.device, isolation))
    draw = None
    if args.fresh_seed:
        args.data, draw = _fresh_draw(args)
    config = EvalConfig(seed=args.seed, device=args.device, sizes=sizes, warmup=args.warmup, runs=args.runs,
                        budget_s=args.time_budget or None, timing=not args.no_timing and bool(sizes),
                        isolation=isolation, jobs=args.jobs)
    data = load_eval_set(Path(args.data), split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    probe = slice_probe(Dataset(Path(args.data)), args.observation)

    def path_of(name: str) -> Path:
        return out / f"{name.replace(':', '_').replace('/', '_')}.json" if several else out

    def save(result) -> None:  # as each method finishes, so an interrupted run keeps what is done
        if draw is not None:
            result.record["draw"] = draw
        write_result(path_of(result.name), result.record, result.predictions, data, result.probe)

    results = evaluate_methods(names, data, config, params, log=log, on_result=save, probe=probe)
    for r in results:
        if r.record["speedup"]:
            save(r)  # now with the speed-up over trimesh-gt measured in this run
        if log:
            log(f"wrote {path_of(r.name)}")
    records = [r.record for r in results]
    if draw is not None:
        print(f"fresh draw: seed {draw['seed']}, kept in {args.data} (verify its records with --data {args.data})")
    print(f"{data.dataset['name']} {data.dataset['version']} {data.dataset['split']}, observed by "
          f"{data.dataset['observation']}: {len(data.sample_ids)} frames x {data.sdf.shape[1]} queries, seed {args.seed}")
    print(accuracy_table(records))
    if config.timing:
        print()
        print(timing_table(records))
    return 0 if all(r.ok for r in results) else 1


def _fresh_draw(args) -> tuple[str, dict]:
    """Generate the fresh test split beside ``--data``; its folder and the records' ``draw``."""
    from benchmark.fresh_draw import draw_block, fresh_config, fresh_seed
    from dataset.reader import read_card
    from generators.pipeline import generate

    if args.split != "test":
        raise UserError("--fresh-seed draws a test split; leave --split at test")
    public = read_card(Path(args.data))
    seed = fresh_seed(public["config"]["seed"])
    config = fresh_config(public, seed, args.fresh_sequences)
    print(f"fresh draw: generating {config.sequences} sequences from seed {seed}", file=sys.stderr)
    report = generate(config, Path(args.fresh_dir) / f"seed-{seed}", workers=1, progress=not args.quiet)
    return str(report.path), draw_block(seed, public)


def _offline(args) -> int:
    """``--predictions``: score values computed elsewhere on the frames of ``--queries-file``."""
    from benchmark.evaluate import EvalConfig
    from benchmark.offline import offline_block, read_offline_predictions, read_queries_meta
    from benchmark.records import new_record, write_result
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
