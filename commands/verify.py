"""``python cli.py verify``: its arguments and its handler."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from core.errors import UserError

NAME = "verify"
HELP = "recompute a result record's metrics from its predictions and dataset (exit 1 on a difference)"


def add_arguments(parser) -> None:
    parser.add_argument("records", nargs="+", help="result record JSON files")
    parser.add_argument("--data", nargs="+", default=[],
                        help="dataset directories DIR/<dataset>/<version> (or folders of draws) the records were "
                             "measured on; a record's withheld draw not found there is looked for in --draw-dir and "
                             "otherwise generated again from the record")
    parser.add_argument("--draw-dir", default="data/draws", help="where withheld draws are kept (default data/draws)")
    parser.add_argument("--rerun", action="store_true",
                        help="also run each record's method again (in its own sandboxed process) on a quarter of its "
                             "frames drawn now, timed next to trimesh-gt here, and flag predictions or speed-ups not "
                             "reproduced")


def dataset_of(record: dict, given: list[Path], draw_dir: Path) -> Path:
    """The dataset a record was scored on: among ``given`` (by content hash), else its withheld
    draw in ``draw_dir``, else that draw generated again from the record's ``draw`` block."""
    from benchmark.harness.fresh_draw import ranked_draw, regenerate
    from leaderboard.build import datasets_by_hash

    roots = [*given, *([draw_dir] if any(draw_dir.glob("seed-*/*/*/dataset.json")) else [])]
    found = datasets_by_hash(roots).get(record["dataset"]["content_hash"])
    if found is not None:
        return found
    if ranked_draw(record) and record["draw"].get("config"):
        seed = record["draw"]["seed"]
        print(f"generating the withheld draw of seed {seed} again from the record into {draw_dir}", file=sys.stderr)
        return regenerate(record["draw"], draw_dir / f"seed-{seed}")
    ds = record["dataset"]
    raise UserError(f"the dataset of this record, {ds['name']} {ds['version']} ({ds['content_hash'][:12]}), is not "
                    "among --data and the record names no withheld draw to generate: give it with --data")


def run(args) -> int:
    from benchmark.harness.record_kinds import kind_of
    from leaderboard.rerun import rerun_record
    from leaderboard.verify import read_record, seal_problems, verify_record

    failed = 0
    for path in args.records:
        try:
            record = json.loads(Path(path).read_text())
            if not kind_of(record).recomputed:        # no stored answers: its schema and signature alone
                _, problems = read_record(Path(path))
                problems += seal_problems(record) if not problems else []
                failed += _report(path, problems, f"schema and signature checked ({record['kind']} records store no "
                                                  "predictions to recompute)")
                continue
            data = dataset_of(record, [Path(d) for d in args.data], Path(args.draw_dir))
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise UserError(f"{path}: not a readable result record ({exc})") from None
        checked = verify_record(Path(path), data)
        if checked.ok and args.rerun and checked.record.get("kind") is None:
            again = rerun_record(Path(path), checked.record, data)
            checked.problems.extend(again.problems)
            if again.ok:
                speed = again.speedup or {}
                print(f"{path}: re-run on {len(again.frames)} frames: predictions within "
                      f"{again.max_prediction_difference_m:.2g} m" + (
                          f", speed-up {speed['measured']:.1f}x (record {speed['claimed']:.1f}x)"
                          if speed.get("measured") else ""))
        failed += _report(path, checked.problems, f"every metric recomputed from its predictions and {data}")
    return 1 if failed else 0


def _report(path: str, problems: list[str], how: str) -> int:
    """Print a record's verdict; 1 if it does not verify."""
    if not problems:
        print(f"{path}: verified ({how})")
        return 0
    print(f"{path}: does not verify", file=sys.stderr)
    for problem in problems:
        print(f"  {problem}", file=sys.stderr)
    return 1
