"""``python cli.py bench``: its arguments and its handler."""

from __future__ import annotations

from pathlib import Path

from benchmark.profilers import BenchOptions
from commands.options import parse_sizes, write_json_out
from core.errors import UserError

NAME = "bench"
HELP = "benchmarks that print side-by-side ratios"
NAMES = ("gt", "posefilm", "skelshell", "generate", "sensors")


def add_arguments(parser) -> None:
    parser.add_argument("name", help="gt: our ground truth vs trimesh; posefilm: PoseFiLM's time per stage; skelshell: "
                                     "SkelShell's time per stage; "
                                     "generate: generation throughput per executor and stage; sensors: the sensor model against its "
                                     "specification; report: render the committed payloads of --bench-dir as docs/results/benchmarks.md")
    parser.add_argument("--sizes", default="1000,5000,20000,50000", help="query counts, comma-separated")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", help="posefilm, skelshell: dataset directory DIR/<dataset>/<version>")
    parser.add_argument("--checkpoint", help="posefilm, skelshell: checkpoint path or shipped name (default: the shipped one)")
    parser.add_argument("--observation", default="ideal", help="skelshell: the observation profile of the timed frame")
    parser.add_argument("--precision", default="fp32", choices=("fp32", "bf16"), help="posefilm: autocast precision")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--sequences", type=int, default=20, help="generate: procedural sequences (x2 frames x5 shapes)")
    parser.add_argument("--frames-per-sequence", type=int, default=2, help="generate: frames per sequence")
    parser.add_argument("--workers", type=int, default=2, help="generate: workers of the parallel runs")
    parser.add_argument("--no-dask", action="store_true", help="generate: leave out the Dask LocalCluster run")
    parser.add_argument("--peers", action="store_true", help="gt: every peer engine (FCPW, Open3D, Warp, libigl, "
                                                             "trimesh) on ordinary and self-overlapping frames, at "
                                                             "1,000 and 20,000 points unless --sizes says otherwise")
    parser.add_argument("--out", help="write the rows as JSON here (report: the Markdown page, default "
                                      "docs/results/benchmarks.md)")
    parser.add_argument("--bench-dir", default="leaderboard/bench", help="report: the folder of committed payloads")


def run(args) -> int:
    if args.name == "report":
        from core.files import atomic_write
        from leaderboard.bench_report import RESULTS_MD, benchmarks_markdown

        out = Path(args.out) if args.out else RESULTS_MD
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(out, benchmarks_markdown(Path(args.bench_dir)).encode())
        print(out)
        return 0
    if args.name not in NAMES:
        raise UserError(f"unknown benchmark {args.name!r}; available: {', '.join(NAMES)}, report")
    from benchmark.profilers import generate, gt, posefilm, sensors, skelshell

    profiler = {"gt": gt, "posefilm": posefilm, "skelshell": skelshell, "generate": generate, "sensors": sensors}[args.name]
    options = BenchOptions(sizes=parse_sizes(args.sizes), seed=args.seed, data=args.data, checkpoint=args.checkpoint,
                           observation=args.observation, precision=args.precision, device=args.device,
                           sequences=args.sequences, frames_per_sequence=args.frames_per_sequence,
                           workers=args.workers, dask=not args.no_dask, peers=args.peers)
    write_json_out(args.out, profiler.run(options, log=print))
    return 0
