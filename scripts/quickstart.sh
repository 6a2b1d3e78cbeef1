#!/usr/bin/env bash
# Install everything into .venv and run the main job on the small default configuration.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
.venv/bin/python -m torchtraj.quickstart "$@"
