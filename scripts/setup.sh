#!/usr/bin/env bash
# Set up a fresh clone: a virtual environment in .venv, and the project with its dev tools
# (editable install). No system package is needed.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  "$PY" -m venv .venv
fi
if ! .venv/bin/python -c "import cdpr_servo, cdpr_calib, cdpr_perception, cdpr_datasets, gtsam, pycolmap, cv2" 2>/dev/null \
   || [ pyproject.toml -nt .venv/.installed ]; then
  echo "setup: installing cdpr-vision and its dependencies into .venv"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[dev]"
  touch .venv/.installed
fi
echo "setup: ready (.venv/bin/cdpr)"
