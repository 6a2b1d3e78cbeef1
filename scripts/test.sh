#!/usr/bin/env bash
# Install everything into .venv, lint, and run the default test suite (slow experiments skipped).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
.venv/bin/ruff check .
.venv/bin/python -m pytest "$@"
