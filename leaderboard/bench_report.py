"""``docs/results/benchmarks.md``: the committed benchmark payloads (``leaderboard/bench/*.json``)
rendered as tables, each under the command that measured it. Nothing in it is typed by hand:
``python cli.py bench report`` writes it, and a test renders it again and compares."""

from __future__ import annotations

import json
from pathlib import Path

from benchmark.learning_curves import fits_markdown
from benchmark.profilers import generate, gt, posefilm, skelshell
from core.errors import UserError

BENCH_DIR = Path("leaderboard/bench")
RESULTS_MD = Path("docs/results/benchmarks.md")
PROFILERS = {"generate": generate, "gt-peers": gt, "posefilm": posefilm, "skelshell": skelshell}

# What each committed payload is and the command that measured it (the payloads do not store their command line).
SECTIONS = (
    ("gt-peers-cpu.json", "Exact ground truth against the peer engines",
     "python cli.py bench gt --peers --out leaderboard/bench/gt-peers-cpu.json"),
    ("generate-cpu.json", "Generation throughput per executor and stage",
     "python cli.py bench generate --out leaderboard/bench/generate-cpu.json"),
    ("posefilm-cpu.json", "PoseFiLM's inference stages on one frame (the paper's section IV-F)",
     "python cli.py bench posefilm --data data/train5k-seed1/synthetic/1.4.0 --sizes 1000,20000 "
     "--out leaderboard/bench/posefilm-cpu.json"),
    ("skelshell-cpu.json", "Where SkelShell's time goes (one `tof-1` frame)",
     "python cli.py bench skelshell --data data/heldout20-seed2/synthetic/1.5.0 --checkpoint skelshell-tof1.pt "
     "--observation tof-1 --sizes 1000,20000 --out leaderboard/bench/skelshell-cpu.json"),
    ("learning-curves.json", "Learning curves: power laws fitted to the validation MAE",
     "python cli.py curves --training baselines/posefilm/weights/posefilm-synthetic.training.json=posefilm "
     "baselines/posefilm/weights/posefilm-literal.training.json=posefilm-literal "
     "baselines/skelshell/weights/skelshell-ideal.training.json=skelshell "
     "\"baselines/skelshell/weights/skelshell-tof1.training.json=skelshell-tof1 (tof-1)\" "
     "--out docs/learning-curves.png --json leaderboard/bench/learning-curves.json"),
)


def _hardware(payload: dict) -> str:
    env = payload.get("environment")
    if not env:
        return ""
    return (f"Measured on {env['cpu']} ({env['cpu_count']} cores, {env['torch_threads']} torch threads, "
            f"GPU: {env['gpu'] or 'none'}), commit {str(env.get('git_commit') or 'unknown')[:7]}.")


def benchmarks_markdown(bench_dir: Path = BENCH_DIR) -> str:
    """The whole page, from the payloads in ``bench_dir``."""
    lines = ["# Benchmark results", "",
             f"Rendered by `python cli.py bench report` from the payloads in `{BENCH_DIR}/`; do not edit by hand.", ""]
    for name, title, command in SECTIONS:
        path = Path(bench_dir) / name
        try:
            payload = json.loads(path.read_text())
        except FileNotFoundError:
            raise UserError(f"{path} is missing; run: {command}") from None
        except json.JSONDecodeError as exc:
            raise UserError(f"{path} is not valid JSON ({exc}); run again: {command}") from None
        body = fits_markdown(payload) if "bench" not in payload else PROFILERS[payload["bench"]].markdown(payload)
        lines += [f"## {title}", "", f"`{command}`", ""] + ([_hardware(payload), ""] if _hardware(payload) else [])
        lines += [body, ""]
    return "\n".join(lines)
