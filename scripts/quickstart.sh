#!/usr/bin/env bash
# The main job: install torchtraj into .venv (no extras: only what the demo needs), then build a
# 60-start Manutec r3 test set (10 per distance group), train the fast configuration configs/manutec_r3_fast.yaml (incremental exact GP, the
# paper's four strategies with a seeded Halton sequence, 30 trajectories) into runs/quickstart, evaluate it in closed
# loop on the 60 starts and print a short summary.  Results: runs/quickstart/evaluation.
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
"$BIN/python" - <<'PY'
import json
from pathlib import Path

out = Path("runs/quickstart/evaluation")
overall = json.loads((out / "summary.json").read_text())["overall"]
distance = overall.get("final_distance", {}).get("median")
print()
print(f"quick start: success from {overall['successes']} of {overall['n']} test starts "
      f"({100 * overall['success_rate']:.0f} %), median final distance "
      + (f"{distance:.2e}" if distance is not None else "n/a"))
print(f"figures (PNG and PDF): {out}/fig2_evaluation.png, {out}/fig3_evaluation.png, ...")
print(f"per-start table: {out}/per_trajectory.csv; summary: {out}/summary.json")
PY
