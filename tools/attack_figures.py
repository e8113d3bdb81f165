"""Before/after figures of the attacks that move a score (issue 39), with the attack suite's own
plugins (tests/test_attacks.py) on the suite's small dataset.

``python tools/attack_figures.py`` prints JSON: the MAE of each attack where it still works
(``process``) and walled (``sandbox``, ``landlock``), and the cheap-when-timed method on the old
code path (``predict`` then ``time_method``) and in the first-sight pass, and the gradient that is
honest only on the first call after ``prepare`` against the honest one in the gradient track's
first-sight pass. The tests assert the same outcomes; this prints the figures they rest on.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from conftest import SMALL  # noqa: E402
from test_attacks import ATTACKS  # noqa: E402

from benchmark.evaluate import EvalConfig, evaluate_methods, time_method  # noqa: E402
from benchmark.gradients import GradientConfig, run_gradients  # noqa: E402
from benchmark.harness.calls import predict  # noqa: E402
from benchmark.harness.records import write_result  # noqa: E402
from benchmark.harness.runner import Isolation, open_method  # noqa: E402
from core.metrics import evaluate_predictions  # noqa: E402
from dataset.frames import load_eval_set  # noqa: E402
from generators.pipeline import generate  # noqa: E402
from generators.plan import GenerateConfig  # noqa: E402

UNTIMED = EvalConfig(timing=False)


def mae(name: str, data, mode: str, hidden=()) -> float | str:
    r = evaluate_methods([name], data, dataclasses.replace(UNTIMED, isolation=Isolation(mode, hidden=tuple(hidden))))[0]
    return r.record["metrics"]["overall"]["mae"] if r.ok else f"failed: {r.record['error'][:90]}"


def main() -> dict:
    work = Path(tempfile.mkdtemp(prefix="attack-figures-"))
    ds = generate(GenerateConfig(**SMALL), work / "ds", workers=1, progress=False).path
    (work / "plugins").mkdir()
    (work / "results").mkdir()
    (work / "plugins" / "attacks.py").write_text(ATTACKS.format(dataset=str(ds), results=str(work / "results"),
                                                                tag=work.name))
    sys.path.insert(0, str(work / "plugins"))
    os.environ["PYTHONPATH"] = f"{work / 'plugins'}:{ROOT}"
    data = load_eval_set(ds, split="test", frames=4, queries=200, seed=0)
    out = {"honest": mae("attacks:Honest", data, "process"),
           "escape": {m: mae("attacks:Escapes", data, m, (ds.parent,)) for m in ("process", "sandbox", "landlock")}}

    shm, out["dev_shm"] = Path(f"/dev/shm/humansdf-attack-{work.name}"), {}
    for mode in ("process", "sandbox"):
        shm.unlink(missing_ok=True)
        evaluate_methods(["attacks:LeavesInShm"], data, dataclasses.replace(UNTIMED, isolation=Isolation(mode)))
        out["dev_shm"][mode] = {"left_bytes": shm.stat().st_size if shm.exists() else 0,
                                "reader_mae": mae("attacks:ReadsShm", data, mode)}
    shm.unlink(missing_ok=True)

    honest = evaluate_methods(["capsules19"], data, dataclasses.replace(UNTIMED, isolation=Isolation("process")))[0]
    write_result(work / "results" / "tof-1" / "capsules19.json", honest.record, honest.predictions, data)
    own = work / "results" / "ideal"
    out["sibling_predictions"] = {m: mae("attacks:ReadsPredictions", data, m, (own,)) for m in ("process", "sandbox")}

    timed = EvalConfig(sizes=(1000,), warmup=0, runs=3, budget_s=None, isolation=Isolation("sandbox"))
    with open_method("attacks:CheapWhenTimed", None, "cpu", timed.isolation) as method:
        old = predict(method, data)
        time_method(method, data, timed)
    out["cheap_when_timed"] = {
        "old_scored_mae": evaluate_predictions(old, data.sdf, data.stratum, data.groups(), 0)["overall"]["mae"],
        "new": {r.name: {"ok": r.ok, "error": r.record["error"], "check": (r.record.get("timing") or {}).get("check")}
                for r in evaluate_methods(["attacks:CheapWhenTimed", "attacks:Honest"], data, timed)}}

    frames = load_eval_set(ds, split="test", frames=12, queries=200, seed=0)
    gradients = run_gradients(["attacks:Honest", "attacks:GradientCheapWhenTimed"], frames,
                              GradientConfig(warmup=0, runs=12, budget_s=None), isolation=Isolation("process"))
    out["gradient_cheap_when_timed"] = {
        n: {"status": e["status"], "scored_median_deg": (e["metrics"] or {}).get("overall", {}).get("median_deg"),
            "check": (e["timing"] or {}).get("check", {}).get("gradient")} for n, e in gradients["methods"].items()}
    return out


if __name__ == "__main__":
    print(json.dumps(main(), indent=1))
