"""``python cli.py train``: its arguments and its handler."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from commands.options import read_config

NAME = "train"
HELP = ("train PoseFiLM or SkelShell (\"method\": \"skelshell\" or \"skelshell-temporal\" in the config; resumable: "
        "best.pt, last.pt, log.csv, training.json)")
ON_INTERRUPT = "RUN_DIR/last.pt holds the last finished epoch; rerun with --resume"


def add_arguments(parser) -> None:
    parser.add_argument("--data", required=True, help="dataset directory DIR/<dataset>/<version> (train and val splits)")
    parser.add_argument("--config", help="JSON training config (configs/*.json); default: the paper's settings")
    parser.add_argument("--out", required=True, help="run directory")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out after its last epoch")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from baselines.posefilm.train import TrainConfig, train

    raw = read_config(Path(args.config)) if args.config else {}
    if isinstance(raw, dict) and raw.get("method") in ("skelshell", "skelshell-temporal"):
        return _train_skelshell(args, raw)
    config = TrainConfig.from_dict(raw)
    record = train(Path(args.data), Path(args.out), config, resume=args.resume, progress=not args.quiet,
                   log=lambda msg: print(msg, file=sys.stderr))
    if os.environ.get("RANK", "0") != "0":        # under torchrun, rank 0 reports
        return 0
    best = record["best"] or {}
    print(f"{record['epochs']} epochs, {record['steps']} steps in {record['seconds'] / 60:.1f} min; best epoch "
          f"{best.get('epoch')}: val MAE {best.get('val_mae', float('nan')):.4f} m, sign "
          f"{100 * best.get('val_sign_accuracy', float('nan')):.1f}%", file=sys.stderr)
    print(Path(args.out) / "best.pt")
    return 0


def _train_skelshell(args, raw: dict) -> int:
    from baselines.skelshell.temporal_train import TemporalConfig, train_temporal
    from baselines.skelshell.train import SkelShellConfig, train

    log = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    if raw["method"] == "skelshell-temporal":
        record = train_temporal(Path(args.data), Path(args.out), TemporalConfig.from_dict(raw), resume=args.resume,
                                log=log)
    else:
        record = train(Path(args.data), Path(args.out), SkelShellConfig.from_dict(raw), resume=args.resume, log=log)
    best = record["best"] or {}
    print(f"{record['epochs']} epochs, {record['steps']} steps in {record['seconds'] / 60:.1f} min; best epoch "
          f"{best.get('epoch')}: val MAE {best.get('val_mae', float('nan')):.4f} m, sign "
          f"{100 * best.get('val_sign_accuracy', float('nan')):.1f}%, missed contacts "
          f"{100 * best.get('val_missed_contact_rate', float('nan')):.1f}%", file=sys.stderr)
    print(Path(args.out) / "best.pt")
    return 0
