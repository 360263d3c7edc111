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
# Optional: Debian's headless chromium, for the test that opens the calibration report in a
# browser (tests/calib/test_report_browser.py; it skips without chromium). Opt in with
# CDPR_INSTALL_CHROMIUM=1 (as root, through apt).
if [ "${CDPR_INSTALL_CHROMIUM:-0}" = 1 ] && ! command -v chromium >/dev/null \
   && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "setup: installing chromium (optional, for the report browser test)"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
fi
echo "setup: ready (.venv/bin/cdpr)"
