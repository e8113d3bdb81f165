"""``python cli.py curves``: its arguments and its handler."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from commands.options import write_json_out
from core.errors import UserError

NAME = "curves"
HELP = "learning curves: validation MAE against training compute, from training.json records"


def add_arguments(parser) -> None:
    parser.add_argument("--training", nargs="+", required=True, help="training.json files, each optionally =LABEL")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--json", help="also write the power-law fits (where each curve would reach the paper's MAE)")


def run(args) -> int:
    from benchmark.learning_curves import extrapolate, read_curve
    from pictures.curves import plot_curves

    curves = []
    for item in args.training:
        path, _, label = item.partition("=")
        try:
            curves.append(read_curve(Path(path), label or None))
        except FileNotFoundError:
            raise UserError(f"{path} does not exist (python cli.py train writes RUN_DIR/training.json)") from None
        except (ValueError, KeyError, json.JSONDecodeError) as exc:
            raise UserError(f"{path} is not a training record: {exc}") from None
    fits = {c.label: extrapolate(c) for c in curves}
    for label, fit in fits.items():
        reach = (fit["queries"] or {}).get("at_target")
        print(f"{label}: final val MAE {fit['final_val_mae']:.4f} m; "
              + (f"the power-law fit reaches {fit['target_mae']} m at {reach:.3g} queries seen" if reach else
                 "the fit does not reach the target"), file=sys.stderr)
    if args.json:
        write_json_out(args.json, fits)
    print(plot_curves(curves, Path(args.out)))
    return 0
