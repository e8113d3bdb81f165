"""Compare two behaviour snapshots (``tools/behaviour_snapshot.sh``): ``python tools/compare_snapshots.py OLD NEW``.

Equal means: the same content hash and shard bytes, the same checkpoint bytes, the same records
but for what a run cannot repeat (times, the environment, the commit), the same prediction
files, pictures, verification output and leaderboard. Prints every difference and a count;
exits 1 if there is a difference.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

VOLATILE = {"environment", "created", "git_commit", "seconds", "timing", "feature_seconds", "threads", "torch",
            "speedup"}


def stable(x):
    """``x`` without the fields a rerun cannot repeat."""
    if isinstance(x, dict):
        return {k: stable(v) for k, v in x.items() if k not in VOLATILE and not k.endswith(("_s", "seconds"))}
    if isinstance(x, list):
        return [stable(v) for v in x]
    return x


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def differences(a: Path, b: Path) -> tuple[int, list[str]]:
    """How many artefacts were compared, and the names of those that differ."""
    checks: list[tuple[str, bool]] = []
    data_a, data_b = (next((p / "data" / "synthetic").iterdir()) for p in (a, b))
    card_a, card_b = (json.loads((d / "dataset.json").read_text()) for d in (data_a, data_b))
    checks.append(("content_hash", card_a["content_hash"] == card_b["content_hash"]))
    checks += [(f"shard {f.name}", sha(f) == sha(data_b / "shards" / f.name)) for f in sorted((data_a / "shards").iterdir())]
    for run in ("run-pf", "run-ss"):
        checks.append((f"{run}/best.pt", sha(a / run / "best.pt") == sha(b / run / "best.pt")))
        checks.append((f"{run}/training.json", stable(json.loads((a / run / "training.json").read_text()))
                       == stable(json.loads((b / run / "training.json").read_text()))))
    for sub in ("eval-ideal", "eval-tof-1", "calib"):
        checks += [(f"{sub}/{f.name}", stable(json.loads(f.read_text())) == stable(json.loads((b / sub / f.name).read_text())))
                   for f in sorted((a / sub).glob("*.json"))]
        checks += [(f"{sub}/{f.name}", sha(f) == sha(b / sub / f.name)) for f in sorted((a / sub).glob("*.npz"))]
    checks.append(("grad.json", stable(json.loads((a / "grad.json").read_text()))
                   == stable(json.loads((b / "grad.json").read_text()))))
    checks.append(("show.png", sha(a / "show.png") == sha(b / "show.png")))
    checks.append(("plan.json protocol", stable(json.loads((a / "plan.json").read_text())["protocol"])
                   == stable(json.loads((b / "plan.json").read_text())["protocol"])))
    for name in ("verify.log", "LB.md"):
        checks.append((name, (a / name).read_text().replace(str(a), "X") == (b / name).read_text().replace(str(b), "X")))
    checks += [(f"site/{f.name}", sha(f) == sha(b / "site" / f.name)) for f in sorted((a / "site").glob("*.png"))]
    return len(checks), [name for name, same in checks if not same]


def main(argv: list[str]) -> int:
    count, different = differences(Path(argv[1]), Path(argv[2]))
    for name in different:
        print(f"different: {name}")
    print(f"{count - len(different)} equal, {len(different)} different")
    return 1 if different else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
