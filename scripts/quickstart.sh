#!/usr/bin/env bash
# Install everything into .venv, then the main job on the small default configuration:
# a 12-trajectory Manutec r3 test set, the learning loop (exact GP, all four strategies,
# 8 trajectories) and its closed-loop evaluation (table, summary and figures under
# runs/quickstart/evaluation).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
.venv/bin/torchtraj testset --config configs/testsets/quickstart.yaml
.venv/bin/torchtraj fit --config configs/quickstart.yaml "$@"
.venv/bin/torchtraj evaluate --config configs/evaluate/quickstart.yaml
