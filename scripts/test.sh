#!/usr/bin/env bash
# Install torchtraj with the dev and ray extras into .venv, lint, and run the default test suite
# (slow experiments skipped).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh dev ray
.venv/bin/ruff check .
.venv/bin/python -m pytest "$@"
