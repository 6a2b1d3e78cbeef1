#!/usr/bin/env bash
# Execute every notebook in notebooks/ and store it with its outputs (figures visible on GitHub).
#   bash scripts/notebooks.sh                      # all notebooks
#   bash scripts/notebooks.sh notebooks/02_strategies.ipynb
# PYTHON: the interpreter whose environment has torchtraj, nbclient and ipykernel (default .venv/bin/python).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-.venv/bin/python}
exec "$PYTHON" scripts/execute_notebooks.py "$@"
