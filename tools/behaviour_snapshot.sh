#!/usr/bin/env bash
# A behaviour snapshot of one checkout, for refactors that must change no byte:
#   tools/behaviour_snapshot.sh CHECKOUT OUT [PYTHON]
# generates a small dataset, trains PoseFiLM and SkelShell for 2 epochs, evaluates every method
# under ideal and tof-1, runs gradients, calibrate, show, plan, verify and leaderboard, all into
# OUT. Take one of the old code (a git worktree) and one of the new, then compare them with
# tools/compare_snapshots.py OLD NEW. About 10 minutes on 2 cores once the Anny cache is built.
set -euo pipefail
CODE=$(cd "$1" && pwd); OUT=$(mkdir -p "$2" && cd "$2" && pwd); PY=${3:-$CODE/.venv/bin/python}
cd "$CODE"
echo '{"model": {"variant": "full"}, "epochs": 2, "batch_size": 4, "queries": 64, "val_every": 1, "val_frames": 3, "val_queries": 200, "warmup_epochs": 1, "cache_shards": 4, "patience": 10}' > "$OUT/pf.json"
echo '{"method": "skelshell", "observation": "tof-1", "net": {"neighbours": 4, "hidden": [32, 32]}, "queries": 256, "epochs": 2, "batch_size": 512, "val_frames": 3, "val_queries": 200}' > "$OUT/ss.json"
run() { local log=$1; shift; "$PY" cli.py "$@" > "$OUT/$log.log" 2>&1 || { echo "failed: $* (see $OUT/$log.log)"; exit 1; }; }
run generate generate --dataset synthetic --out "$OUT/data" --sequences 9 --frames-per-sequence 1 --queries 600 \
  --shard-size 4 --split-ratios 0.6/0.2/0.2 --observations ideal,tof-1 --workers 2 --quiet
D=$OUT/data/synthetic/$(ls "$OUT/data/synthetic")
run validate validate --data "$D"
run train-pf train --data "$D" --config "$OUT/pf.json" --out "$OUT/run-pf" --quiet
run train-ss train --data "$D" --config "$OUT/ss.json" --out "$OUT/run-ss" --quiet
for obs in ideal tof-1; do
  run "eval-$obs" evaluate --method all --data "$D" --observation "$obs" --frames 4 --queries 300 --no-timing \
    --out "$OUT/eval-$obs" --quiet
done
run grad gradients --method capsules19,skelshell-tof1 --data "$D" --observation tof-1 --frames 3 --queries 200 --runs 3 \
  --out "$OUT/grad.json" --quiet
run calib calibrate --method capsules19,skelshell-tof1 --data "$D" --observation tof-1 --calibration-frames 15 \
  --frames 15 --queries 600 --out "$OUT/calib" --quiet
run show show --data "$D" --observation tof-1 --method capsules19 --out "$OUT/show.png"
run plan plan --method capsules19 --scenes 2 --out "$OUT/plan.json" --quiet
run verify verify "$OUT"/eval-ideal/*.json --data "$D"
"$PY" cli.py leaderboard --results "$OUT/eval-tof-1" --data "$D" --out "$OUT/site" --markdown "$OUT/LB.md" > "$OUT/lb.log" 2>&1
echo "snapshot in $OUT"
