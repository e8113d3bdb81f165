"""``python cli.py generate``: its arguments and its handler."""

from __future__ import annotations

import sys

from commands.options import env, parse_ratios
from generators.bodies import BODY_MODELS
from generators.plan import DATASETS, GenerateConfig
from generators.sensors.profiles import PROFILES

NAME = "generate"
HELP = "generate a dataset (resumable; same bytes for any --workers)"
ON_INTERRUPT = "finished shards are kept; rerun the same command to resume"


def add_arguments(parser) -> None:
    d = GenerateConfig()
    parser.add_argument("--dataset", default=d.dataset, help=f"one of: {', '.join(DATASETS)}")
    parser.add_argument("--body", default=d.body, help=f"body model, one of: {', '.join(BODY_MODELS)}")
    parser.add_argument("--out", default="data", help="output root; the dataset goes to OUT/<dataset>/<version>")
    parser.add_argument("--sequences", type=int, default=d.sequences,
                        help="motion sequences (mocap datasets: at most this many takes, the first by path)")
    parser.add_argument("--mocap-dir", help="cmu-mocap, hdm05-mocap: your motion-capture files (default $HSDF_MOCAP_DIR)")
    parser.add_argument("--amass-dir", help="cmu, grab, humaneva, hdm05: your AMASS download (default $HSDF_AMASS_DIR)")
    parser.add_argument("--smplh-dir", help="--body smplh: your SMPL-H model files (default $HSDF_SMPLH_DIR)")
    parser.add_argument("--frames-per-sequence", type=int, default=None,
                        help="frames taken per sequence (default 4; cmu, cmu-mocap 10)")
    parser.add_argument("--total-frames", type=int, default=None,
                        help="frames over the whole set, spread evenly over its sequences (default for grab, humaneva, "
                             "hdm05, hdm05-mocap: 2000, as in the paper)")
    parser.add_argument("--stream-frames", type=int, default=None, metavar="N",
                        help="a contiguous set for the streaming track: N consecutive frames per sequence at 30 Hz, "
                             "each of the --variants shapes fixed for its take (replaces --frames-per-sequence)")
    parser.add_argument("--variants", type=int, default=d.variants,
                        help=f"shape variants per frame (default {d.variants}); with --stream-frames, per take")
    parser.add_argument("--queries", type=int, default=d.queries, help="query points per sample (Q)")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--split-ratios", "--split", dest="split_ratios", type=parse_ratios, default=None, metavar="TRAIN/VAL/TEST",
                        help="split ratios over the --split-by units (default 0.9/0.05/0.05; grab, humaneva, hdm05, "
                             "hdm05-mocap: 0/0/1); the old spelling --split stays for one release")
    parser.add_argument("--split-by", choices=("sequence", "subject"), default=None,
                        help="what a split keeps whole (default: subject for synthetic, sequence for recorded motion, "
                             "the paper's CMU protocol)")
    parser.add_argument("--train-vertices", action="store_true", help="store mesh vertices in train shards too")
    parser.add_argument("--observations", default=",".join(PROFILES),
                        help=f"observation profiles written into every split, comma-separated (default: all: "
                             f"{','.join(PROFILES)}; ideal is always written)")
    parser.add_argument("--shard-size", type=int, default=d.shard_size, help="samples per shard (default 50, as the paper)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (local, or the LocalCluster's)")
    parser.add_argument("--executor", default="local", choices=("local", "dask"),
                        help="local processes, or Dask (a LocalCluster of --workers unless --scheduler is given)")
    parser.add_argument("--scheduler", help="a running Dask scheduler, e.g. tcp://HOST:8786 (implies --executor dask); "
                                            "its workers must see --out at the same path")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from generators.pipeline import generate
    from generators.plan import AMASS_DATASETS, MOCAP_DATASETS, GenerateConfig, default_frames, default_split

    d = GenerateConfig()

    from generators.executors import Executor

    executor = Executor("dask" if args.scheduler else args.executor, args.workers, args.scheduler)
    frames = default_frames(args.dataset)
    if args.frames_per_sequence is not None or args.total_frames is not None:
        frames = {"frames_per_sequence": d.frames_per_sequence if args.frames_per_sequence is None
                  else args.frames_per_sequence, "total_frames": args.total_frames}
    if args.stream_frames is not None and args.total_frames is None:
        frames = {"frames_per_sequence": d.frames_per_sequence, "stream_frames": args.stream_frames}
    elif args.stream_frames is not None:
        frames = {**frames, "stream_frames": args.stream_frames}
    config = GenerateConfig(dataset=args.dataset, body=args.body, sequences=args.sequences, **frames,
                            variants=args.variants, queries=args.queries, seed=args.seed,
                            split_ratios=args.split_ratios or default_split(args.dataset), split_by=args.split_by,
                            train_vertices=args.train_vertices, observations=args.observations,
                            shard_size=args.shard_size,
                            mocap_dir=args.mocap_dir or env("HSDF_MOCAP_DIR", args.dataset in MOCAP_DATASETS),
                            amass_dir=args.amass_dir or env("HSDF_AMASS_DIR", args.dataset in AMASS_DATASETS),
                            smplh_dir=args.smplh_dir or env("HSDF_SMPLH_DIR", args.body == "smplh"))
    report = generate(config, args.out, progress=not args.quiet, executor=executor,
                      warn=lambda line: print(line, file=sys.stderr))
    rate = report.samples / report.seconds if report.built_shards else float("nan")
    print(f"{report.samples} samples, {report.built_shards} shards built in {report.seconds:.1f} s"
          + (f" ({rate:.2f} samples/s)" if report.built_shards else " (nothing left to build)"), file=sys.stderr)
    print(report.path)
    return 0
