#!/usr/bin/env bash
# Install torchtraj with the dev and ray extras into .venv, lint, and run the default test suite
# (slow experiments skipped) on two pytest-xdist worker processes (TORCHTRAJ_TEST_WORKERS=0 runs
# it in one process; arguments go to pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh dev ray
.venv/bin/ruff check .
.venv/bin/python -m pytest -n "${TORCHTRAJ_TEST_WORKERS:-2}" "$@"
