#!/usr/bin/env bash
# The main job: install torchtraj into .venv (no extras: only what the demo needs), then build a
# 60-start Manutec r3 test set (10 per distance group), train the fast configuration configs/manutec_r3_fast.yaml (incremental exact GP, the
# paper's four strategies with a seeded Halton sequence, 30 trajectories) into runs/quickstart, evaluate it in closed
# loop on the 60 starts, without and with the LQR-PI hand-over, and print both rates.  Results:
# runs/quickstart/evaluation and runs/quickstart/evaluation_handover.
# Set TORCHTRAJ_SKIP_INSTALL=1 to use an environment that is already installed (TORCHTRAJ_BIN:
# the directory of its `torchtraj`, default .venv/bin).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${TORCHTRAJ_SKIP_INSTALL:-0}" != "1" ]; then
    bash scripts/setup_env.sh
fi
BIN=${TORCHTRAJ_BIN:-.venv/bin}
"$BIN/torchtraj" testset --config configs/testsets/quickstart.yaml
"$BIN/torchtraj" fit --config configs/manutec_r3_fast.yaml --run.run_dir runs/quickstart "$@"
"$BIN/torchtraj" evaluate --config configs/evaluate/quickstart.yaml --progress false > /dev/null
"$BIN/torchtraj" evaluate --config configs/evaluate/quickstart_handover.yaml --progress false > /dev/null
"$BIN/python" - <<'PY'
import json
from pathlib import Path

out = Path("runs/quickstart/evaluation")
plain = json.loads((out / "summary.json").read_text())["overall"]
handover = json.loads((Path("runs/quickstart/evaluation_handover") / "summary.json").read_text())["overall"]
print()
print(f"quick start, success (closest distance < 0.15, no box exit): {plain['successes']} of {plain['n']}")
print(f"quick start, reached 1e-3 with the LQR-PI hand-over: {handover['reached']} of {handover['n']}")
print(f"figures (PNG and PDF): {out}/fig2_evaluation.png, {out}/fig3_evaluation.png, ...")
print(f"per-start tables: {out}/per_trajectory.csv, {out}_handover/per_trajectory.csv")
PY
