#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment in .venv and install torchtraj into it
# (editable), with the extras named by the arguments: `bash scripts/setup_env.sh dev ray`.
# torch is installed first at the version this project is tested with (a CPU build), so the
# rest of the requirements do not pull another torch.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "torch==${TORCHTRAJ_TORCH_VERSION:-2.13.0}"
EXTRAS=$(IFS=,; echo "$*")
.venv/bin/python -m pip install --quiet -e ".${EXTRAS:+[$EXTRAS]}"
