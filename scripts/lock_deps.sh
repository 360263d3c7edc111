#!/usr/bin/env bash
# Regenerate constraints.txt: resolve the newest releases pyproject.toml allows in a
# throw-away environment and record them. Run scripts/test_latest.sh first: lock what passes.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
PY=${PYTHON:-python3}
"$PY" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install -q --upgrade pip
"$tmp/venv/bin/python" -m pip install -q -e ".[dev]"
{
  echo "# The versions cdpr-vision is tested with (CI and scripts/setup.sh install exactly these)."
  echo "# CPython $("$tmp/venv/bin/python" -c 'import sys; print(*sys.version_info[:2], sep=".")') on $(uname -s) $(uname -m). Regenerate with scripts/lock_deps.sh; test against the"
  echo "# newest releases with scripts/test_latest.sh (CI runs it when they differ from these)."
  "$tmp/venv/bin/python" -m pip freeze --exclude-editable | grep -v '^#' | grep -iv '^cdpr'
} > constraints.txt.new
mv constraints.txt.new constraints.txt
echo "lock_deps: wrote constraints.txt ($(grep -vc '^#' constraints.txt) packages)"
